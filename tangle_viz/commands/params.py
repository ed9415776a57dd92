"""`tangle-viz params`: every knob with its default, unit, allowed range and meaning.

tangle-viz params                                   # the table
tangle-viz params --json                            # the same, for scripts
tangle-viz params --write start.toml                # a starting file to edit
tangle-viz params --config a.toml --set blur_sigma=2 --write b.toml   # derive one file from another
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from detector import Params
from detector.params import range_text
from tangle_viz.commands.args import Parser
from tangle_viz.config import build_params, to_toml
from tangle_viz.errors import UsageError
from tangle_viz.imageio import write_text_atomic


def parser() -> Parser:
    p = Parser(prog="tangle-viz params", description="Print every detector parameter, or write them as TOML.")
    p.add_argument("--config", metavar="FILE.toml", help="start from this file instead of the defaults")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override one parameter")
    p.add_argument("--write", metavar="FILE.toml", help="write the parameters as a commented TOML file")
    p.add_argument("--force", action="store_true", help="let --write replace an existing file")
    p.add_argument("--json", action="store_true", help="print the table as JSON")
    return p


def knob_rows(params: Params) -> list[dict]:
    """One dict per knob: name, value, default, unit, range (text, min, max, choices), meaning."""
    rows = []
    for f in Params.knobs():
        m = f.metadata
        default, value = Params().to_dict()[f.name], params.to_dict()[f.name]
        rows.append(
            {
                "name": f.name,
                "value": value,
                "default": default,
                "unit": m["unit"],
                "range": range_text(f),
                "min": m["lo"],
                "max": m["hi"],
                "choices": list(m["choices"]) if m["choices"] else None,
                "meaning": m["meaning"],
            }
        )
    return rows


def _text(v) -> str:
    if isinstance(v, list):
        return ",".join(v) if v else "(none)"
    return f"{v:g}" if isinstance(v, float) else str(v)


def table(rows: list[dict], show_value: bool) -> str:
    """A plain-text table; with `show_value` a value column, starred where it differs from the default."""
    head = ["parameter"] + (["value"] if show_value else []) + ["default", "unit", "range", "meaning"]
    body = []
    for r in rows:
        value = [_text(r["value"]) + (" *" if r["value"] != r["default"] else "")] if show_value else []
        body.append([r["name"]] + value + [_text(r["default"]), r["unit"], r["range"], r["meaning"]])
    widths = [max(len(row[i]) for row in [head] + body) for i in range(len(head) - 1)]
    lines = []
    for row in [head, ["-" * w for w in widths] + ["-------"]] + body:
        lines.append("  ".join(c.ljust(w) for c, w in zip(row, widths)) + "  " + row[-1])
    if show_value:
        lines.append("\n* differs from the default")
    return "\n".join(lines)


def main(argv) -> int:
    args = parser().parse_args(argv)
    params = build_params(args.config, args.set)
    if args.write:
        out = Path(args.write)
        if out.suffix.lower() != ".toml":
            raise UsageError(f"--write {out}: the file name must end in .toml")
        if out.is_dir():
            raise UsageError(f"--write {out}: is a directory")
        if out.exists() and not args.force:
            raise UsageError(f"--write {out}: file exists (add --force to replace it)")
        write_text_atomic(out, to_toml(params))  # a write error (disk full): one line, exit 1, as for every output
        print(f"parameters written: {out}", file=sys.stderr)
        return 0
    rows = knob_rows(params)
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        print(table(rows, show_value=bool(args.config or args.set)))
    return 0
