"""`tangle-viz bench` runs end to end and reports what the README's Speed table is made of.

The whole bench runs once for the file (`bench_run`, with the smallest counts its options take
and a stand-in mBEST folder), the batch part once (`test_batch_part_...`): each test checks its
part of that one run's report."""

from __future__ import annotations

import contextlib
import functools
import io
import json
import os
import subprocess
import sys
from dataclasses import replace

import cv2
import numpy as np
import pytest

import detector
from detector import workspace
from helpers import demo_scene
from tangle_viz.cli import main
from tangle_viz.evaluation import bench
from tangle_viz.scenes import backgrounds

MBEST_SIZE = (672, 896)  # width, height of the mBEST photographs


def write_mbest_folder(folder, per_set: int = 2) -> None:
    """A stand-in for the mBEST data set: S1 and S2, `per_set` JPEGs each at the photographs' size."""
    img = cv2.resize(demo_scene().image, MBEST_SIZE)
    for k, s in enumerate(("S1", "S2")):
        (folder / s / "images").mkdir(parents=True)
        for i in range(per_set):  # each one other (shifted), to tell which are taken
            assert cv2.imwrite(str(folder / s / "images" / f"img{i}.jpg"), np.roll(img, 40 * i + 100 * k, axis=1))


@pytest.fixture(scope="module")
def bench_run(tmp_path_factory):
    """(exit code, JSON report, markdown table, what it printed) of one `tangle-viz bench`."""
    tmp = tmp_path_factory.mktemp("bench")
    write_mbest_folder(tmp / "mbest")
    out, md = tmp / "bench.json", tmp / "bench.md"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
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
                str(tmp / "mbest"),
                "--json",
                str(out),
                "--markdown",
                str(md),
            ]
        )
    return rc, json.loads(out.read_text()), md.read_text(), printed.getvalue()


def test_bench_reports_every_method_size_stage_and_variant(bench_run):
    rc, report, table, printed = bench_run
    assert rc == 0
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
    assert report["yardstick_ms"] > 0 and f"{report['yardstick_ms']:.1f} ms here" in table
    assert "| strands | 640x480 |" in table and "| paper | 1280x720 |" in table
    assert table in printed
    sets = {r["set"] for r in report["real"]}
    # the stand-in mBEST folder; the synthetic photo backgrounds with scikit-image only
    assert sets == {"mbest photographs"} | ({"synthetic, photo backgrounds"} if backgrounds.available() else set())
    for r in report["real"]:
        assert r["size"] == ("640x480" if r["set"] == "synthetic, photo backgrounds" else "672x896")
        assert r["times_yardstick"] == round(r["ms_per_image"] / r["yardstick_ms"], 2)
        assert f"`{r['method']}` (no hints) on {r['set']} ({r['images']} at {r['size']})" in table
    assert {r["method"] for r in report["real"]} == {detector.DEFAULT_METHOD, "paper"}


def test_bench_times_the_mbest_photographs_against_the_yardstick_at_their_size(bench_run):
    rows = [r for r in bench_run[1]["real"] if r["set"] == "mbest photographs"]
    # the default method and the paper's, both with no hints, against one yardstick timed in the same rounds
    assert [r["method"] for r in rows] == [detector.DEFAULT_METHOD, "paper"]
    assert len({r["yardstick_ms"] for r in rows}) == 1
    for row in rows:
        assert row["size"] == "672x896" and row["images"] == 1  # --real 1
        assert row["runs"] == 3 and row["ms_per_image"] > 0 and row["yardstick_ms"] > 0  # at least 3 rounds
        assert row["times_yardstick"] == round(row["ms_per_image"] / row["yardstick_ms"], 2)
    assert set(rows[0]["stages_ms"]) == set(bench.stages_of(detector.DEFAULT_METHOD))
    assert {"windows+patches", "fit+decide", "merge"} <= set(rows[1]["stages_ms"])


def assert_taken(images, folder, *names) -> None:
    expected = [cv2.imread(str(folder / s / "images" / f"img{i}.jpg")) for s, i in names]
    assert len(images) == len(expected) and all(np.array_equal(a, b) for a, b in zip(images, expected))


def test_real_images_take_every_kth_mbest_photograph(tmp_path, monkeypatch):
    monkeypatch.setattr(backgrounds, "available", lambda: False)  # the mBEST part only: no images drawn
    write_mbest_folder(tmp_path)
    sets = bench.real_images(tmp_path, 3)
    assert list(sets) == ["mbest photographs"]
    # 4 files, sorted (S1/img0, S1/img1, S2/img0, S2/img1), every 4 // 3 = 1st, the first 3
    assert [s.shape for s in sets["mbest photographs"]] == [(896, 672, 3)] * 3
    assert_taken(sets["mbest photographs"], tmp_path, ("S1", 0), ("S1", 1), ("S2", 0))
    assert_taken(bench.real_images(tmp_path, 2)["mbest photographs"], tmp_path, ("S1", 0), ("S2", 0))  # every 2nd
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


def test_batch_part_reports_the_speed_up_and_the_memory_read_within_one_run(tmp_path, monkeypatch):
    from tangle_viz.scenes import synth

    synth.generate(str(tmp_path / "set"), n=6, seed=4)
    # the free cores are read as the bench reads them, in a fraction of its 2 s
    monkeypatch.setattr(bench, "free_cores", functools.partial(bench.free_cores, seconds=0.2))
    b = bench.bench_batch(str(tmp_path / "set"), 3, 6, 2, 0, rounds=2)
    sp, mem = b["speed"], b["memory"]
    assert sp["rounds"] == 2 and len(sp["eval_wall_s_each"]["jobs_1"]) == len(sp["eval_wall_s_each"]["jobs_2"]) == 2
    assert sp["jobs_1"]["eval_wall_s"] in sp["eval_wall_s_each"]["jobs_1"]
    assert sp["speedup_eval_wall"] == round(sp["jobs_1"]["eval_wall_s"] / sp["jobs_2"]["eval_wall_s"], 2)
    assert all(0 < cores <= 2 * 1.05 for cores in sp["cores_free_for_the_workers"])  # two processes' CPU shares
    # the timed runs are not watched: no reading within the run, no worker's peak
    for timed in (sp["jobs_1"], sp["jobs_2"], mem["small"]):
        assert "at_checkpoint" not in timed and timed["peak_worker_rss_mb"] is None
    # the large run is read within the run, after `small` images, and at its end
    early, large = mem["in_run"], mem["large"]
    assert early["images_done"] >= 3 and 30 < early["peak_rss_mb"] <= large["peak_rss_mb"] < 1000
    assert 30 < early["peak_worker_rss_mb"] <= large["peak_worker_rss_mb"] < 1000
    # VmHWM is the larger of a recorded high-water mark (Linux records it only as memory is
    # given back) and the current RSS, whose per-CPU counters are read approximately: a peak
    # read in the run can exceed the one read at its end by a little (seen once: 0.999)
    assert mem["in_run_rss_ratio"] >= 0.98
    assert mem["in_run_rss_ratio"] == round(large["peak_rss_mb"] / early["peak_rss_mb"], 3)
    text = "\n".join(bench.batch_lines(b))
    assert "medians of 2 runs each" in text and f"after {early['images_done']} images vs at the end" in text
