"""`tangle-viz bench` runs end to end and reports what the README's Speed table is made of."""

from __future__ import annotations

import json
from dataclasses import replace

import detector
from detector import native
from tangle_viz import bench
from tangle_viz.cli import main


def test_bench_reports_every_method_size_stage_and_variant(tmp_path, capsys):
    out, md = tmp_path / "bench.json", tmp_path / "bench.md"
    rc = main(["bench", "--repeat", "2", "--ref-repeat", "1", "--rec-repeat", "1", "--photos", "1",
               "--json", str(out), "--markdown", str(md)])
    assert rc == 0
    report = json.loads(out.read_text())
    rows = {(r["method"], r["size"]): r for r in report["methods"]}
    assert set(rows) == {(m, f"{w}x{h}") for m in detector.METHODS for w, h in bench.SIZES}
    for (method, _), row in rows.items():
        assert row["runs"] == 2 and row["ms_per_image"] > 0
        assert row["times_yardstick"] == round(row["ms_per_image"] / report["yardstick_ms"], 2)
        assert set(bench.stages_of(method)) <= set(row["stages_ms"])
    assert report["machine"]["c_kernels"] == (native.lib is not None)
    assert set(report["variants_640x480"]) == set(bench.VARIANTS)
    for times in report["variants_640x480"].values():
        assert set(times) == set(detector.METHODS) and all(t > 0 for t in times.values())
    assert report["reference"]["same_tangles"] is True
    assert {c["method"] for c in report["cliff"]} == set(detector.METHODS)
    assert all(c["warnings"] for c in report["cliff"])  # the filter passed most of the image
    table = md.read_text()
    assert report["yardstick_ms"] > 0 and f"{report['yardstick_ms']:.1f} ms here" in table
    assert "| strands | 640x480 |" in table and "| paper | 1280x720 |" in table
    assert table in capsys.readouterr().out


def test_same_tangles_tells_rounding_from_a_difference():
    result = detector.detect(bench.draw.demo_scene().image, method="paper")
    assert result.tangles
    t = result.tangles[0]
    near = (replace(t, x=t.x + 1e-9),) + result.tangles[1:]
    far = (replace(t, x=t.x + 1e-3),) + result.tangles[1:]
    other_top = (replace(t, over_angle_deg=t.under_angle_deg, under_angle_deg=t.over_angle_deg),) + result.tangles[1:]
    assert bench.same_tangles(result.tangles, near)
    assert not bench.same_tangles(result.tangles, far)
    assert not bench.same_tangles(result.tangles, other_top) or t.over_angle_deg == t.under_angle_deg
    assert not bench.same_tangles(result.tangles, result.tangles[1:])
