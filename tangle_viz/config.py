"""Parameters from a TOML file and `--set KEY=VALUE` overrides, validated by `Params`."""

from __future__ import annotations

import tomllib
from pathlib import Path

from detector import Params

from .errors import UsageError


def parse_value(text: str):
    """A `--set` value: a TOML literal (number, string, list, ...) or else the bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def load_config(path) -> dict:
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise UsageError(f"{path}: config file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise UsageError(f"{path}: cannot read config ({e})") from None
    except tomllib.TOMLDecodeError as e:
        raise UsageError(f"{path}: malformed TOML ({e})") from None
    if "params" in data and isinstance(data["params"], dict):
        data = {**{k: v for k, v in data.items() if k != "params"}, **data["params"]}
    return data


def build_params(config=None, sets=(), colors=()) -> Params:
    """Defaults, then the config file, then `--set` pairs, then `--color` options."""
    values = {}
    source = "config"
    try:
        if config:
            values.update(load_config(config))
        source = "--set"
        for item in sets:
            if "=" not in item:
                raise UsageError(f"--set {item!r}: expected KEY=VALUE")
            key, _, raw = item.partition("=")
            values[key.strip()] = parse_value(raw.strip())
        if colors:
            values["colors"] = list(colors)
        return Params.from_dict(values)
    except ValueError as e:
        where = f"{config}" if source == "config" else source
        raise UsageError(f"{where}: {e}") from None


def to_toml(params: Params) -> str:
    """Every knob as TOML, with its unit and meaning as a comment."""
    lines = ["# tangle-viz parameters (tangle-viz params --write FILE.toml)", "[params]"]
    for f in Params.knobs():
        v = getattr(params, f.name)
        if isinstance(v, tuple):
            text = "[" + ", ".join(f'"{c}"' for c in v) + "]"
        elif isinstance(v, str):
            text = f'"{v}"'
        else:
            text = repr(v)
        lines.append(f"# {f.metadata['meaning']} [{f.metadata['unit']}]")
        lines.append(f"{f.name} = {text}")
    return "\n".join(lines) + "\n"
