"""The JSON Lines contract: one object per image (schema in the README), made by `Result.to_dict`."""

from __future__ import annotations

import dataclasses
import json

from detector import Params, Result
from detector.result import JSON_SEPARATORS


def result_record(image: str, result: Result, params: Params | None = None, elapsed_ms: float | None = None) -> dict:
    """The JSON line of one image; `params` / `elapsed_ms` replace the ones `result` carries."""
    changes = {k: v for k, v in (("params", params), ("elapsed_ms", elapsed_ms)) if v is not None}
    return (dataclasses.replace(result, **changes) if changes else result).to_dict(image)


def error_record(image: str, message: str) -> dict:
    return {"image": image, "error": message}


def dumps(record: dict) -> str:
    return json.dumps(record, sort_keys=False, separators=JSON_SEPARATORS)
