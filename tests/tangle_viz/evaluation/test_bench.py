"""`tangle-viz bench` runs end to end and reports what the README's Speed table is made of."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace

import detector
from detector import workspace
from tangle_viz.cli import main
from tangle_viz.evaluation import bench


def test_bench_reports_every_method_size_stage_and_variant(tmp_path, capsys):
    out, md = tmp_path / "bench.json", tmp_path / "bench.md"
    rc = main(
        [
            "bench",
            "--repeat",
            "2",
            "--ref-repeat",
            "1",
            "--rec-repeat",
            "1",
            "--photos",
            "1",
            "--real",
            "1",
            "--mbest",
            str(tmp_path / "no-mbest"),
            "--json",
            str(out),
            "--markdown",
            str(md),
        ]
    )
    assert rc == 0
    report = json.loads(out.read_text())
    rows = {(r["method"], r["size"]): r for r in report["methods"]}
    assert set(rows) == {(m, f"{w}x{h}") for m in detector.METHODS for w, h in bench.SIZES}
    for (method, _), row in rows.items():
        assert row["runs"] == 2 and row["ms_per_image"] > 0
        assert row["times_yardstick"] == round(row["ms_per_image"] / report["yardstick_ms"], 2)
        assert set(bench.stages_of(method)) <= set(row["stages_ms"])
    assert report["machine"]["c_kernels"] == (workspace.COMPILED is not None)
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
    for r in report["real"]:  # no mBEST folder here: only the synthetic photo backgrounds (with scikit-image)
        assert r["set"] == "synthetic, photo backgrounds" and r["size"] == "640x480"
        assert r["times_yardstick"] == round(r["ms_per_image"] / r["yardstick_ms"], 2)
        assert f"`{r['method']}` (no hints) on {r['set']} (1 at 640x480)" in table
    assert not report["real"] or {r["method"] for r in report["real"]} == {detector.DEFAULT_METHOD, "paper"}


def test_bench_times_the_mbest_photographs_against_the_yardstick_at_their_size(tmp_path, demo_scene):
    import cv2
    import numpy as np

    img = cv2.resize(demo_scene.image, (672, 896))
    for s in ("S1", "S2"):
        (tmp_path / s / "images").mkdir(parents=True)
        for i in range(2):
            cv2.imwrite(str(tmp_path / s / "images" / f"img{i}.jpg"), np.roll(img, 40 * i, axis=1))
    sets = bench.real_images(tmp_path, 3)
    assert len(sets["mbest photographs"]) == 3 and sets["mbest photographs"][0].shape == (896, 672, 3)
    rows = bench.bench_real({"mbest photographs": sets["mbest photographs"]}, 1)
    # the default method and the paper's, both with no hints, against one yardstick timed in the same rounds
    assert [r["method"] for r in rows] == [detector.DEFAULT_METHOD, "paper"]
    assert len({r["yardstick_ms"] for r in rows}) == 1
    for row in rows:
        assert row["set"] == "mbest photographs" and row["size"] == "672x896" and row["images"] == 3
        assert row["runs"] == 1 and row["ms_per_image"] > 0 and row["yardstick_ms"] > 0
        assert row["times_yardstick"] == round(row["ms_per_image"] / row["yardstick_ms"], 2)
    assert set(rows[0]["stages_ms"]) == set(bench.stages_of(detector.DEFAULT_METHOD))
    assert {"windows+patches", "fit+decide", "merge"} <= set(rows[1]["stages_ms"])
    assert bench.real_images(tmp_path / "absent", 3).get("mbest photographs") is None


def test_same_tangles_tells_rounding_from_a_difference(demo_scene):
    result = detector.detect(demo_scene.image, method="paper")
    assert result.tangles
    t = result.tangles[0]
    near = (replace(t, x=t.x + 1e-9),) + result.tangles[1:]
    far = (replace(t, x=t.x + 1e-3),) + result.tangles[1:]
    other_top = (replace(t, over_angle_deg=t.under_angle_deg, under_angle_deg=t.over_angle_deg),) + result.tangles[1:]
    assert bench.same_tangles(result.tangles, near)
    assert not bench.same_tangles(result.tangles, far)
    assert not bench.same_tangles(result.tangles, other_top) or t.over_angle_deg == t.under_angle_deg
    assert not bench.same_tangles(result.tangles, result.tangles[1:])


def test_a_childs_peak_memory_is_its_own():
    # the kernel's ru_maxrss of a child starts from its parent's peak at the fork; the bench
    # reads each process's own high-water mark instead
    ballast = bytearray(300 * 2**20)
    ballast[::4096] = b"\1" * len(ballast[::4096])  # resident, not just reserved
    child = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; sys.stdout.write('up\\n'); sys.stdout.flush(); time.sleep(30)"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout.readline() == "up\n"
        kb = bench._high_water_kb(child.pid)
        assert kb is not None and kb < 100 * 1024
        assert bench._high_water_kb("self") > 300 * 1024
        assert child.pid in bench._children_of(os.getpid())
    finally:
        child.kill()
        child.wait()
    del ballast


def test_progress_lines_tell_how_many_images_are_done(tmp_path):
    log = tmp_path / "stderr.txt"
    assert bench._images_done(log) == 0  # not written yet
    log.write_text(
        "eval [##.....] 100/1000 3 s, ETA 27 s  img0099.jpg\nwarning: x\n"
        "eval [####...] 200/1000 6 s, ETA 24 s  img0201.png\n"
    )
    assert bench._images_done(log) == 200


def test_batch_memory_is_read_within_one_run(tmp_path):
    from tangle_viz.scenes import synth

    synth.generate(str(tmp_path / "set"), n=6, seed=3)
    run = bench._eval_in_child(str(tmp_path / "set"), 6, 2, tmp_path, checkpoint=3)
    early = run["at_checkpoint"]
    assert early["images_done"] >= 3 and 30 < early["peak_rss_mb"] <= run["peak_rss_mb"] < 1000
    assert 30 < early["peak_worker_rss_mb"] <= run["peak_worker_rss_mb"] < 1000
    timed = bench._eval_in_child(str(tmp_path / "set"), 6, 2, tmp_path)
    assert "at_checkpoint" not in timed and timed["peak_worker_rss_mb"] is None  # not watched while timed


def test_batch_part_reports_the_speed_up_and_the_memory(tmp_path):
    from tangle_viz.scenes import synth

    synth.generate(str(tmp_path / "set"), n=6, seed=4)
    b = bench.bench_batch(str(tmp_path / "set"), 3, 6, 2, 0, rounds=2)
    sp, mem = b["speed"], b["memory"]
    assert sp["rounds"] == 2 and len(sp["eval_wall_s_each"]["jobs_1"]) == len(sp["eval_wall_s_each"]["jobs_2"]) == 2
    assert sp["jobs_1"]["eval_wall_s"] in sp["eval_wall_s_each"]["jobs_1"]
    assert sp["speedup_eval_wall"] == round(sp["jobs_1"]["eval_wall_s"] / sp["jobs_2"]["eval_wall_s"], 2)
    # VmHWM is the larger of a recorded high-water mark (Linux records it only as memory is
    # given back) and the current RSS, whose per-CPU counters are read approximately: a peak
    # read in the run can exceed the one read at its end by a little (seen once: 0.999)
    assert mem["in_run"]["images_done"] >= 3 and mem["in_run_rss_ratio"] >= 0.98
    assert mem["in_run_rss_ratio"] == round(mem["large"]["peak_rss_mb"] / mem["in_run"]["peak_rss_mb"], 3)
    text = "\n".join(bench.batch_lines(b))
    assert "medians of 2 runs each" in text and f"after {mem['in_run']['images_done']} images vs at the end" in text
