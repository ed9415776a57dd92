"""Read a saved recording back into plain Python (used by tests and tools); say what is wrong with a file that
is no readable recording (`recording_problem`, for `tangle-viz view`).

`read_entities(path)` -> {entity_path: [row, ...]}, each row a dict of column name -> value
(timeline columns by name, e.g. "step"; components as "Archetype:field"; every component
value is a list). Wall-clock `log_time` is left out.
"""

from __future__ import annotations

import warnings
from collections import defaultdict

import rerun.chunk as rc


def read_entities(path, content: str | None = None) -> dict[str, list[dict]]:
    reader = rc.RrdReader(str(path))
    store = reader.recordings()[0]
    stream = reader.stream(store=store)
    if content:
        stream = stream.filter(content=content)
    out: dict[str, list[dict]] = defaultdict(list)
    for chunk in stream.to_chunks():
        rb = chunk.to_record_batch()
        cols = [n for n in rb.schema.names if n not in ("log_time", "rerun.controls.RowId")]
        data = {n: rb.column(n).to_pylist() for n in cols}
        for i in range(rb.num_rows):
            out[chunk.entity_path].append({n: data[n][i] for n in cols})
    return dict(out)


def has_blueprint(path) -> bool:
    return bool(rc.RrdReader(str(path)).blueprints())


RRD_MAGIC = (b"RRF2", b"RRF1", b"RRF0")  # the first bytes of a Rerun recording file


def recording_problem(path) -> str | None:
    """What makes `path` no readable recording, in a few words (None: it reads): empty, not a
    recording (another kind of file), truncated or damaged, or holding no recording."""
    with open(path, "rb") as f:
        head = f.read(4)
    if not head:
        return "empty file, not a recording"
    if head not in RRD_MAGIC:
        return "not a Rerun recording (.rrd)"
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")  # a file with no footer: "legacy format", scanned whole
        try:
            recordings = rc.RrdReader(path).recordings()
        except (RuntimeError, OSError, ValueError) as e:
            return f"truncated or damaged recording ({' '.join(str(e).split())})"
    if head == RRD_MAGIC[0] and any("no footer" in str(w.message) for w in said):
        # a recording of this format ends with a footer once it is complete (`rec.disconnect()`);
        # cut short between two messages, what is left reads as a whole
        return "truncated or damaged recording (no footer: it was not written to the end)"
    return None if recordings else "holds no recording"
