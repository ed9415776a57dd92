"""The JSON Lines contract: one object per image (schema in the README)."""

from __future__ import annotations

import json

from detector import Params, Result


def result_record(image: str, result: Result, params: Params, elapsed_ms: float) -> dict:
    rec = {
        "image": image,
        "width": result.width,
        "height": result.height,
        "method": result.method,
        "params": params.to_dict(),
        "elapsed_ms": round(elapsed_ms, 2),
        "tangles": [t.to_json() for t in result.tangles],
    }
    if result.warnings:
        rec["warnings"] = list(result.warnings)
    return rec


def size_warnings(result, params) -> list[str]:
    """Warnings about the image's size against the parameters (an image smaller than a window)."""
    if result.width < params.window_width or result.height < params.window_height:
        return [
            f"{result.width}x{result.height} px is smaller than one {params.window_width}x"
            f"{params.window_height} window: searched as one window clipped to the image"
        ]
    return []


def error_record(image: str, message: str) -> dict:
    return {"image": image, "error": message}


def dumps(record: dict) -> str:
    return json.dumps(record, sort_keys=False, separators=(", ", ": "))
