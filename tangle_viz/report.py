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
        "strands": [s.to_json() for s in result.strands],
        "groups": [g.to_json() for g in result.groups],
    }
    if result.warnings:
        rec["warnings"] = list(result.warnings)
    return rec


def error_record(image: str, message: str) -> dict:
    return {"image": image, "error": message}


def dumps(record: dict) -> str:
    return json.dumps(record, sort_keys=False, separators=(", ", ": "))
