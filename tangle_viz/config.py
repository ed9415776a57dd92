"""Parameters from a TOML file and `--set KEY=VALUE` overrides, validated by `Params`."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

from detector import Params
from detector.params import range_text
from tangle_viz.errors import UsageError, shown


def parse_value(text: str):
    """A `--set` value: a TOML literal (number, string, list, ...) or else the bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
    except RecursionError:
        raise UsageError(f"{_short(text)}: nested too deeply") from None


def _short(text: str, limit: int = 40) -> str:
    return text if len(text) <= limit else text[:limit] + "..."


def load_config(path) -> dict:
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{shown(path)}: cannot read config (is a directory)")
    if p.exists() and not p.is_file():  # a FIFO or a device would block or never end
        raise UsageError(f"{shown(path)}: cannot read config (not a regular file)")
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise UsageError(f"{shown(path)}: config file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        why = e.strerror.lower() if isinstance(e, OSError) and e.strerror else str(e)
        raise UsageError(f"{shown(path)}: cannot read config ({why})") from None
    except tomllib.TOMLDecodeError as e:
        raise UsageError(f"{shown(path)}: malformed TOML ({e})") from None
    except RecursionError:
        raise UsageError(f"{shown(path)}: malformed TOML (nested too deeply)") from None
    if "params" in data:
        if not isinstance(data["params"], dict):
            raise UsageError(f"{shown(path)}: 'params' must be a table ([params]), got {type(data['params']).__name__}")
        data = {**{k: v for k, v in data.items() if k != "params"}, **data["params"]}
    for key, value in data.items():
        if isinstance(value, dict):  # e.g. [params.blur_sigma] or a misspelt [parms]
            raise UsageError(f"{shown(path)}: [{key}] is a table, expected 'key = value' lines under [params]")
    return data


def build_params(config=None, sets=(), colors=()) -> Params:
    """Defaults, then the config file, then `--set` pairs, then `--color` options.

    Each layer is validated on its own, so an error names the layer it came from."""
    params = Params()
    if config:
        try:
            params = params.with_updates(**load_config(config))
        except ValueError as e:
            raise UsageError(f"{config}: {e}") from None
    overrides = {}
    for item in sets:
        key, eq, raw = item.partition("=")
        if not eq or not key.strip():
            raise UsageError(f"--set {item!r}: expected KEY=VALUE")
        overrides[key.strip()] = parse_value(raw.strip())
    try:
        params = params.with_updates(**overrides)
    except ValueError as e:
        raise UsageError(f"--set: {e}") from None
    if colors:
        try:
            params = params.with_updates(colors=list(colors))
        except ValueError as e:
            raise UsageError(f"--color: {e}") from None
    return params


def to_toml(params: Params) -> str:
    """Every knob as TOML, with its meaning, unit and allowed range as a comment."""
    lines = ["# tangle-viz parameters (tangle-viz params --write FILE.toml)", "[params]"]
    for f in Params.knobs():
        v = getattr(params, f.name)
        if isinstance(v, tuple):
            text = "[" + ", ".join(json.dumps(c) for c in v) + "]"
        elif isinstance(v, str):
            text = json.dumps(v)  # a JSON string is a valid TOML basic string
        else:
            text = repr(v)
        unit = f"unit {f.metadata['unit']}; " if f.metadata["unit"] not in ("", "-") else ""
        lines.append(f"# {f.metadata['meaning']} ({unit}allowed {range_text(f)})")
        lines.append(f"{f.name} = {text}")
    return "\n".join(lines) + "\n"
