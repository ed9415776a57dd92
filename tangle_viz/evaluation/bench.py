"""`tangle-viz bench`: how fast the detector runs on one core, stage by stage, and what a
recording costs; with `--batch`, how batch evaluation scales.

Everything is measured in the same run, on images drawn here (`tangle_viz.scenes.draw`), as the
median of repeated runs (the main table's interleaved across methods and sizes), with OpenCV
held to one thread:

- every method of `detector.METHODS` on the demo scene at 640x480 and 1280x720: time per image
  and per stage (each method's own stages);
- the straightforward implementation (`paper_oracle`) on the same 640x480 image, and
  how many times slower it is than `paper`;
- per method, a recording of every intermediate result of that image: time and size;
- per method, synthetic photos with their strands' colours as the filter, and the cliff case:
  an orange wire on a floor of nearly the same colour with wood grain, where the colour filter
  passes most of the image and the edge maps fill it: time, against the typical (demo and
  photo) time of the same size, and the warning in the result;
- the default method and `paper`, with no hints, on real photographs (the mBEST ones from
  ../shared/data/mbest when present, 672x896) and on synthetic images with photo/print
  backgrounds (640x480), each set against the yardstick at its size timed in the same rounds
  (issues 16 and 20);
- `--batch`: `tangle-viz eval` on synthetic images with one worker and with `--jobs N`, and
  the peak memory over a small and a large set (slow: it draws the images first).

The machine (CPU model from /proc/cpuinfo, cores, load average) is part of the report,
because the numbers mean little without it. `--json OUT` writes all of it, `--markdown OUT`
the table for the README.
"""

from __future__ import annotations

import os

# one core: numpy's BLAS must not spread over threads either (read when numpy loads)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import functools  # noqa: E402
import inspect  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import re  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

import detector  # noqa: E402
from detector.common.blur import gaussian_blur  # noqa: E402
from detector.common.compass import MASKS, MAX_RESPONSE  # noqa: E402
from detector.common.preprocess import select  # noqa: E402
from detector.workspace import COMPILED  # noqa: E402
from tangle_viz import memory  # noqa: E402
from tangle_viz.scenes import draw  # noqa: E402

SIZES = ((640, 480), (1280, 720))
PAPER_STAGES = ("colour", "blur", "compass", "otsu", "windows+patches", "fit+decide", "merge")


def stages_of(method: str) -> tuple[str, ...]:
    """The stages a method reports with `timings` (the paper's preprocessing split in two here)."""
    if method == detector.paper.method.NAME:
        return PAPER_STAGES
    return tuple(getattr(inspect.getmodule(detector.METHODS[method]), "STAGES", ()))


CLIFF_COLORS = ("orange",)


# --- the images ------------------------------------------------------------------------------------


def clutter_scene(size=(640, 480), seed: int = 0) -> np.ndarray:
    """Two orange wires crossing on a wood-grain floor of nearly their colour: the colour
    filter passes most of the image and the edge maps fill it with grain."""
    from tangle_viz.scenes import synth

    rng = np.random.default_rng(seed)
    grain = synth.make_background(rng, "wood", size)
    lum = cv2.cvtColor(grain.astype(np.uint8), cv2.COLOR_BGR2GRAY).astype(np.float32)
    lum = (lum - lum.mean()) / max(float(lum.std()), 1e-3)
    floor = np.array([105, 140, 235], np.float32) * (1 + 0.35 * lum[..., None])  # BGR, a salmon-orange
    w, h = size
    strands = [
        draw.Strand(draw.line((w / 2, h / 2), 30, 0.9 * w), 14 * w / 640, (30, 130, 240)),
        draw.Strand(draw.line((w / 2, h / 2), 120, 0.9 * h), 12 * w / 640, (40, 120, 230)),
    ]
    return draw.render(strands, size, np.clip(floor, 0, 255)).image


# --- the machine -------------------------------------------------------------------------------------


def machine() -> dict:
    model = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": model,
        "cores": os.cpu_count(),
        "load_average": [round(v, 2) for v in os.getloadavg()],
        "python": platform.python_version(),
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "opencv_threads": cv2.getNumThreads(),
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "c_kernels": COMPILED is not None,
        "keep_freed_memory": memory.in_effect(),
    }


# --- timing ------------------------------------------------------------------------------------------


def _median_ms(values) -> float:
    return round(statistics.median(values) * 1000.0, 3)


def time_runs(fn, repeat: int, warmup: int = 1) -> list[float]:
    """Wall seconds of `repeat` calls of fn(), after `warmup` unmeasured ones."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def yardstick(gray: np.ndarray) -> None:
    """The issue's scale for the targets ("the eight compass convolutions plus eight Otsu
    thresholds alone take about 6 ms here"), done the plain way with OpenCV: eight 3x3
    correlations in float, clipped to 0..255, eight Otsu thresholds. Timed beside the detector,
    it says how fast the machine is: 20 ms was set where this took about 6 ms."""
    for mask in MASKS.values():
        r = cv2.filter2D(gray, cv2.CV_32F, mask.astype(np.float32), borderType=cv2.BORDER_REPLICATE)
        edge = cv2.convertScaleAbs(cv2.max(r, 0.0), alpha=255.0 / MAX_RESPONSE)
        cv2.threshold(edge, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)


YARDSTICK_TARGETS_MS = 6.0  # the yardstick's time where the targets were set (issue 6)


def _reports_stages(method: str) -> bool:
    return "timings" in inspect.signature(detector.METHODS[method]).parameters


def bench_method(method: str, image: np.ndarray, params, repeat: int) -> dict:
    """Median time per image and, where the method reports them, per stage (ms)."""
    return bench_methods([(method, image, params)], repeat)[0]


def bench_methods(cases, repeat: int, also=None) -> list[dict]:
    """`bench_method` of each (method, image, params), the runs interleaved (one of each case,
    `repeat` times over): a slow spell of a shared machine then falls on every case alike
    rather than on one row of the table. `also` (a callable) is timed in the same rounds and
    its median (ms) appended as the last item."""
    ws = memory.workspace()  # the command line's: compiled kernels unless TANGLE_VIZ_NO_NATIVE=1
    fns = [functools.partial(detector.METHODS[m], workspace=ws) for m, _, _ in cases]
    stages = [_reports_stages(m) for m, _, _ in cases]
    for fn, (_, image, params) in zip(fns, cases):
        fn(image, params)  # warm-up
    totals, cpu, laps, results = ([[] for _ in cases] for _ in range(4))
    extra = []
    if also is not None:
        also()
    for _ in range(repeat):
        if also is not None:
            t0 = time.perf_counter()
            also()
            extra.append(time.perf_counter() - t0)
        for k, (fn, (_, image, params)) in enumerate(zip(fns, cases)):
            t = {} if stages[k] else None
            c0, t0 = time.process_time(), time.perf_counter()
            result = fn(image, params, timings=t) if stages[k] else fn(image, params)
            totals[k].append(time.perf_counter() - t0)
            cpu[k].append(time.process_time() - c0)
            laps[k].append(t)
            results[k] = result
    rows = []
    for k, (method, image, params) in enumerate(cases):
        row = {
            "method": method,
            "size": f"{image.shape[1]}x{image.shape[0]}",
            "runs": repeat,
            "ms_per_image": _median_ms(totals[k]),
            "ms_min": round(min(totals[k]) * 1000, 3),
            "cpu_ms_per_image": _median_ms(cpu[k]),
            "tangles": len(results[k].tangles),
            "warnings": list(results[k].warnings),
        }
        if stages[k] and method == detector.paper.method.NAME:
            row["stages_ms"] = _paper_stage_medians(image, params, laps[k], repeat)
        elif stages[k]:
            row["stages_ms"] = {name: _median_ms([t.get(name, 0.0) for t in laps[k]]) for name in stages_of(method)}
        rows.append(row)
    return rows + ([_median_ms(extra)] if also is not None else [])


def _paper_stage_medians(image, params, laps, repeat) -> dict:
    """The method's own laps; its preprocessing lap split into colour and blur by timing the
    two calls it makes (preprocess.select, then grayscale and Gaussian blur) on their own."""
    out = {}
    colour = time_runs(lambda: select(image, params), repeat)
    filtered = select(image, params)[1]
    blur = time_runs(
        lambda: gaussian_blur(cv2.cvtColor(filtered, cv2.COLOR_BGR2GRAY), params.blur_sigma, params.blur_ksize), repeat
    )
    out["colour"], out["blur"] = _median_ms(colour), _median_ms(blur)
    out["preprocess (colour+blur, in the run)"] = _median_ms([t.get("preprocess", 0.0) for t in laps])
    for name in PAPER_STAGES[2:]:
        out[name] = _median_ms([t.get(name, 0.0) for t in laps])
    return out


def bench_recording(method: str, image, params, repeat: int) -> dict:
    from tangle_viz.viz.stream import write_recording

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.rrd"
        runs = time_runs(lambda: write_recording(path, image, params, method), repeat)
        size = path.stat().st_size
    return {
        "method": method,
        "size": f"{image.shape[1]}x{image.shape[0]}",
        "runs": repeat,
        "s_per_image": round(statistics.median(runs), 3),
        "mb": round(size / 1e6, 3),
    }


VARIANTS = {  # how else the detector can run: environment of a fresh process
    "library call (glibc's default malloc)": {"TANGLE_VIZ_KEEP_FREED_MEMORY": "0"},
    "without the C code (numpy only)": {"TANGLE_VIZ_NO_NATIVE": "1"},
}


def bench_variants(repeat: int) -> dict:
    """Each method on the 640x480 demo scene in a fresh process per variant: as a program of
    its own calls `detector.detect` (malloc left as it is: `tangle_viz.memory`), and where the
    C code was not built. Median ms per image, by variant and method."""
    code = (
        "import json, sys\nimport cv2\nfrom tangle_viz import memory\n"
        "from tangle_viz.evaluation import bench\nfrom tangle_viz.scenes import draw\nimport detector\n"
        "cv2.setNumThreads(1)\n"
        "if sys.argv[2] == '1': memory.keep_freed_memory()\n"
        "img = draw.demo_scene().image\n"
        "rows = bench.bench_methods([(m, img, detector.Params()) for m in detector.METHODS], int(sys.argv[1]))\n"
        "print(json.dumps({r['method']: r['ms_per_image'] for r in rows}))\n"
    )
    out = {}
    for name, env in VARIANTS.items():
        keep = "0" if env.get("TANGLE_VIZ_KEEP_FREED_MEMORY") == "0" else "1"
        done = subprocess.run(
            [sys.executable, "-c", code, str(repeat), keep],
            capture_output=True,
            text=True,
            env={**os.environ, **env, "PYTHONPATH": str(Path(__file__).resolve().parents[2])},
        )
        if done.returncode != 0:
            raise RuntimeError(f"bench variant {name!r} failed: {done.stderr.strip()[-500:]}")
        out[name] = json.loads(done.stdout.strip().splitlines()[-1])
    return out


def same_tangles(a, b, tol: float = 1e-6) -> bool:
    """The same tangles up to rounding, as tests/detector/paper/test_fast_matches_reference.py compares them:
    positions and angles within `tol` (px, degrees), the same passes and votes, confidences
    within 1e-9."""

    def angle(u, v):
        d = abs(u - v) % 180.0
        return min(d, 180.0 - d)

    return len(a) == len(b) and all(
        abs(p.x - q.x) <= tol
        and abs(p.y - q.y) <= tol
        and angle(p.over_angle_deg, q.over_angle_deg) <= tol
        and angle(p.under_angle_deg, q.under_angle_deg) <= tol
        and p.passes == q.passes
        and p.votes == q.votes
        and abs(p.confidence - q.confidence) <= 1e-9
        for p, q in zip(a, b)
    )


def _oracle():
    """The window-by-window implementation of the paper (tests/detector/paper/paper_oracle.py), which only
    a source checkout has; None elsewhere."""
    here = Path(__file__).resolve().parents[2] / "tests" / "detector" / "paper"
    if not (here / "paper_oracle.py").is_file():
        return None
    if str(here) not in sys.path:
        sys.path.append(str(here))
    import paper_oracle

    return paper_oracle


def bench_reference(image, params, repeat: int, fast_ms: float) -> dict | None:
    reference = _oracle()
    if reference is None:
        return None
    runs = time_runs(lambda: reference.detect(image, params), repeat, warmup=0)
    ms = _median_ms(runs)
    slow, fast = reference.detect(image, params).tangles, detector.paper.method.detect(image, params).tangles
    return {
        "size": f"{image.shape[1]}x{image.shape[0]}",
        "runs": repeat,
        "ms_per_image": ms,
        "times_slower_than_paper": round(ms / fast_ms, 1) if fast_ms else None,
        "same_tangles": same_tangles(slow, fast),
        "same_tangles_bitwise": slow == fast,
    }


# --- batch ---------------------------------------------------------------------------------------------


def _high_water_kb(pid) -> int | None:
    """A process's peak resident memory since it started its program (Linux: VmHWM), or None.
    Not getrusage's ru_maxrss: the kernel carries that over from the process that forked it
    (a child's maxrss includes its parent's peak at the fork), which made a small eval look
    as big as the bench process that started it."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return None


def _children_of(pid: int) -> list[int]:
    kids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    # the command name in parentheses may hold spaces: the parent pid follows it
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        kids.append(int(entry))
            except (OSError, ValueError, IndexError):
                pass
    return kids


def _eval_in_child(dataset: str, n: int, jobs: int, workdir: Path, checkpoint: int | None = None) -> dict:
    """`tangle-viz eval` on the first n images in a fresh process: wall time, evaluate's own
    wall time and the peak resident memory of the process (its own, read as it ends). With
    `checkpoint`, also its largest worker's (read every 50 ms while the workers run: not in
    the timed runs, where the reading would take CPU from them) and both peaks so far when
    the progress line says that many images are done ("at_checkpoint"): the same run's
    processes, the same images up to there, so a rise after it is growth."""
    out = workdir / f"eval_{n}_{jobs}.json"
    usage = workdir / f"rusage_{n}_{jobs}.json"
    code = (
        "import json, resource, sys\n"
        "from tangle_viz.cli import main\n"
        "rc = main(sys.argv[1:-1])\n"  # first: eval starts its workers before its imports, as on the command line
        "from tangle_viz.evaluation.bench import _high_water_kb\n"
        "me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)\n"
        "json.dump({'rc': rc, 'self_kb': _high_water_kb('self'),\n"
        "           'cpu_s': me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime},\n"
        "          open(sys.argv[-1], 'w'))\n"
    )
    argv = ["eval", dataset, "--limit", str(n), "--jobs", str(jobs), "--json", str(out)]
    if checkpoint is None:
        argv.append("--no-progress")
    errors = workdir / f"stderr_{n}_{jobs}.txt"
    t0 = time.perf_counter()
    with open(errors, "w") as err:  # a file, not a pipe: nobody reads a pipe while this polls
        child = subprocess.Popen(
            [sys.executable, "-c", code, *argv, str(usage)],
            stdout=subprocess.DEVNULL,
            stderr=err,
            env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])},
        )
        workers, at_checkpoint = {}, None
        while checkpoint is not None and child.poll() is None:
            for pid in _children_of(child.pid):
                kb = _high_water_kb(pid)
                if kb is not None:
                    workers[pid] = max(workers.get(pid, 0), kb)
            if at_checkpoint is None and (done := _images_done(errors)) >= checkpoint:
                at_checkpoint = {
                    "images_done": done,
                    "peak_rss_kb": _high_water_kb(child.pid),
                    "peak_worker_rss_kb": max(workers.values()) if workers else None,
                }
            time.sleep(0.05)
        child.wait()
    wall = time.perf_counter() - t0
    if child.returncode not in (0, 1) or not usage.exists():
        raise RuntimeError(f"eval failed: {errors.read_text().strip()[-500:]}")
    ru = json.loads(usage.read_text())
    report = json.loads(out.read_text())
    mb = lambda kb: None if kb is None else round(kb / 1024, 1)  # noqa: E731
    row = {
        "images": n,
        "jobs": jobs,
        "wall_s": round(wall, 2),
        "eval_wall_s": report["totals"]["wall_s"],
        "cpu_s": round(ru["cpu_s"], 2),
        "cores_busy": round(ru["cpu_s"] / wall, 2),
        "load_average_after": round(os.getloadavg()[0], 2),
        "peak_rss_mb": mb(ru["self_kb"]),
        "peak_worker_rss_mb": mb(max(workers.values()) if workers else None),
    }
    if at_checkpoint is not None:
        row["at_checkpoint"] = {
            "images_done": at_checkpoint["images_done"],
            "peak_rss_mb": mb(at_checkpoint["peak_rss_kb"]),
            "peak_worker_rss_mb": mb(at_checkpoint["peak_worker_rss_kb"]),
        }
    return row


def _images_done(progress_file: Path) -> int:
    """The last "D/T" count that eval's progress lines (one per tenth) have written."""
    try:
        found = re.findall(r"\] (\d+)/\d+", progress_file.read_text())
    except OSError:
        return 0
    return int(found[-1]) if found else 0


def free_cores(n: int, seconds: float = 2.0) -> float:
    """How many cores n busy processes get right now (sum of their CPU shares): on a shared
    machine, the most a speed-up with n workers can show."""
    code = (
        "import time\nt = time.perf_counter(); c = time.process_time()\n"
        f"while time.perf_counter() - t < {seconds}: pass\n"
        "print((time.process_time() - c) / (time.perf_counter() - t))\n"
    )
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True) for _ in range(n)]
    return round(sum(float(p.communicate()[0]) for p in procs), 2)


def _ratio(a, b):
    return None if a is None or not b else round(a / b, 3)


BATCH_ROUNDS = 5  # pairs of eval runs (one worker, then N) for the speed-up: one pair varies by +-25 % here


def bench_batch(dataset: str | None, small: int, large: int, jobs: int, seed: int, rounds: int = BATCH_ROUNDS) -> dict:
    """`tangle-viz eval` with one worker and with `jobs`, `rounds` pairs in turn (the speed-up
    is the ratio of their medians), then the memory over `large` images against `small`."""
    from tangle_viz.scenes import synth

    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if dataset is None:
            dataset = str(work / "synth")
            t0 = time.perf_counter()
            synth.generate(dataset, max(small, large), seed)
            made = round(time.perf_counter() - t0, 1)
        else:
            made = None
        cores_before = free_cores(jobs)
        pairs = [
            (_eval_in_child(dataset, small, 1, work), _eval_in_child(dataset, small, jobs, work)) for _ in range(rounds)
        ]
        cores_after = free_cores(jobs)
        big = _eval_in_child(dataset, large, jobs, work, checkpoint=small) if large > small else None

    def median_run(runs):  # the run with the median evaluate wall time
        return sorted(runs, key=lambda r: r["eval_wall_s"])[len(runs) // 2]

    one, many = median_run([a for a, _ in pairs]), median_run([b for _, b in pairs])
    out = {
        "dataset": "generated" if made is not None else dataset,
        "generated_s": made,
        "speed": {
            "jobs_1": one,
            f"jobs_{jobs}": many,
            "rounds": rounds,
            "eval_wall_s_each": {
                "jobs_1": [a["eval_wall_s"] for a, _ in pairs],
                f"jobs_{jobs}": [b["eval_wall_s"] for _, b in pairs],
            },
            "cores_free_for_the_workers": [cores_before, cores_after],
            "speedup_eval_wall": round(one["eval_wall_s"] / many["eval_wall_s"], 2),
            "speedup_process_wall": round(one["wall_s"] / many["wall_s"], 2),
        },
    }
    if big:
        early = big.get("at_checkpoint") or {}
        out["memory"] = {
            "small": many,
            "large": big,
            "peak_rss_ratio": _ratio(big["peak_rss_mb"], many["peak_rss_mb"]),
            # the same run after `small` images and at its end: growth, not other images
            "in_run": early,
            "in_run_rss_ratio": _ratio(big["peak_rss_mb"], early.get("peak_rss_mb")),
            "in_run_worker_rss_ratio": _ratio(big["peak_worker_rss_mb"], early.get("peak_worker_rss_mb")),
        }
    return out


# --- the whole benchmark -----------------------------------------------------------------------------------


def bench_photos(method: str, repeat: int, per_size: int) -> dict:
    """`method` on synthetic photos (tangle_viz.scenes.synth, seed 0, each with its strands' colours
    as the filter): the median over the images of each one's median time, per size."""
    from tangle_viz.scenes import synth

    out = {}
    for size in SIZES:
        times, cpu = [], []
        for i in range(per_size):
            image, _, truth = synth.make_image(np.random.default_rng([0, i]), size, True)
            params = detector.Params(colors=tuple(s["color"] for s in truth["strands"]))
            row = bench_method(method, image, params, repeat)
            times.append(row["ms_per_image"])
            cpu.append(row["cpu_ms_per_image"])
        out[f"{size[0]}x{size[1]}"] = {
            "images": per_size,
            "ms_per_image": statistics.median(times),
            "cpu_ms_per_image": statistics.median(cpu),
            "ms_each": times,
        }
    return out


MBEST = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "mbest"  # ../shared beside the repo


def real_images(mbest_dir, n: int) -> dict[str, list[np.ndarray]]:
    """The images `bench_real` times: `n` of the mBEST photographs (every k-th of
    `mbest_dir`/S*/images/*.jpg, sorted; none when the folder is absent) and `n` synthetic
    images on photo/print backgrounds (`synth --backgrounds photo`, seed 0; none without
    scikit-image), by name."""
    from tangle_viz.scenes import backgrounds, synth

    out = {}
    files = sorted(Path(mbest_dir).glob("S*/images/*.jpg")) if mbest_dir else []
    if files:
        step = max(1, len(files) // n)
        out["mbest photographs"] = [cv2.imread(str(f)) for f in files[::step][:n]]
    if backgrounds.available():
        rng = [np.random.default_rng([0, i]) for i in range(n)]
        out["synthetic, photo backgrounds"] = [synth.make_image(r, synth.SMALL, backgrounds="photo")[0] for r in rng]
    return out


# the methods `bench_real` times with no hints (no colours, no mask), and their targets there as
# multiples of the yardstick at the image's size: issue 16 (strands, mBEST), issue 20 (paper, textured photos)
REAL_METHODS = (detector.DEFAULT_METHOD, detector.paper.method.NAME)


def bench_real(sets: dict, repeat: int, methods=REAL_METHODS) -> list[dict]:
    """Each method (no hints) on each set of `real_images`, with the yardstick at the set's
    size timed in the same rounds (one image of every method, then the yardstick, image by
    image): per set and method, the median over images and rounds (ms), the yardstick's and
    their ratio (issue 16's target: `strands` at most 2x on the mBEST photographs; issue 20's:
    `paper` at most 4x on textured photos)."""
    params = detector.Params()
    ws = memory.workspace()
    fns = {m: functools.partial(detector.METHODS[m], workspace=ws) for m in methods}
    rows = []
    for name, images in sets.items():
        gray = gaussian_blur(cv2.cvtColor(images[0], cv2.COLOR_BGR2GRAY), params.blur_sigma, params.blur_ksize)
        for fn in fns.values():
            fn(images[0], params)
        yardstick(gray)
        times, laps, yard = {m: [] for m in methods}, {m: [] for m in methods}, []
        for _ in range(repeat):
            for img in images:
                for m, fn in fns.items():
                    t = {}
                    t0 = time.perf_counter()
                    fn(img, params, timings=t)
                    times[m].append(time.perf_counter() - t0)
                    laps[m].append(t)
                t0 = time.perf_counter()
                yardstick(gray)
                yard.append(time.perf_counter() - t0)
        y = _median_ms(yard)
        for m in methods:
            ms = _median_ms(times[m])
            rows.append(
                {
                    "set": name,
                    "method": m,
                    "size": f"{images[0].shape[1]}x{images[0].shape[0]}",
                    "images": len(images),
                    "runs": repeat,
                    "ms_per_image": ms,
                    "yardstick_ms": y,
                    "times_yardstick": round(ms / y, 2),
                    "stages_ms": {k: _median_ms([t.get(k, 0.0) for t in laps[m]]) for k in _lap_names(m)},
                }
            )
    return rows


def _lap_names(method: str) -> tuple[str, ...]:
    """The names of the laps `method` reports with `timings` (`paper`: its own, preprocessing whole)."""
    if method == detector.paper.method.NAME:
        return ("preprocess",) + PAPER_STAGES[2:]
    return stages_of(method)


def run(
    repeat: int,
    ref_repeat: int,
    rec_repeat: int,
    batch: dict | None = None,
    log=print,
    photos: int = 3,
    real: int = 10,
    mbest_dir=MBEST,
) -> dict:
    cv2.setNumThreads(1)
    report = {
        "machine": machine(),
        "repeat": repeat,
        "methods": [],
        "note": "wall time, median of repeated runs, one OpenCV thread; the machine is shared, see load_average",
    }
    params = detector.Params()
    images = {size: draw.demo_scene(size).image for size in SIZES}
    cases = [(method, images[size], params) for method in detector.METHODS for size in SIZES]
    gray = gaussian_blur(cv2.cvtColor(images[SIZES[0]], cv2.COLOR_BGR2GRAY), params.blur_sigma, params.blur_ksize)
    *rows, scale = bench_methods(cases, repeat, also=lambda: yardstick(gray))
    report["yardstick_ms"] = scale
    log(f"  yardstick 640x480 (8 compass correlations + 8 Otsu, plain OpenCV): {scale:.1f} ms")
    for row in rows:
        row["times_yardstick"] = round(row["ms_per_image"] / scale, 2)
        report["methods"].append(row)
        log(
            f"  {row['method']:>8} {row['size']:>9}: {row['ms_per_image']:8.1f} ms per image"
            f" ({row['times_yardstick']}x the yardstick)"
        )
    typical = {(r["method"], r["size"]): r["ms_per_image"] for r in report["methods"]}
    for method in detector.METHODS:
        small, large = typical[(method, "640x480")], typical[(method, "1280x720")]
        report.setdefault("size_ratio_1280x720_to_640x480", {})[method] = round(large / small, 2)
    report["variants_640x480"] = bench_variants(repeat)
    for name, times in report["variants_640x480"].items():
        log(f"  {name}: " + ", ".join(f"{m} {t:.1f} ms" for m, t in times.items()))
    fast = typical[(detector.paper.method.NAME, "640x480")]
    report["reference"] = bench_reference(images[SIZES[0]], params, ref_repeat, fast)
    if report["reference"]:
        log(f"  reference 640x480: {report['reference']['ms_per_image']:.0f} ms per image")
    report["recordings"] = [
        bench_recording(method, images[SIZES[0]], params, rec_repeat) for method in detector.METHODS
    ]
    for rec in report["recordings"]:
        log(f"  {rec['method']} recording 640x480: {rec['s_per_image']:.2f} s, {rec['mb']:.2f} MB")
    report["photos"] = {method: bench_photos(method, max(3, repeat // 3), photos) for method in detector.METHODS}
    for method, sizes in report["photos"].items():
        for size, row in sizes.items():
            log(
                f"  {method} synthetic photos {size}: {row['ms_per_image']:.0f} ms per image"
                f" (median of {row['images']})"
            )
    report["real"] = bench_real(real_images(mbest_dir, real), max(3, repeat // 10)) if real else []
    for row in report["real"]:
        log(
            f"  {row['method']} on {row['set']} ({row['images']} at {row['size']}): {row['ms_per_image']:.0f} ms per"
            f" image, {row['times_yardstick']}x the yardstick at that size ({row['yardstick_ms']:.1f} ms)"
        )
    cliff_params = detector.Params(colors=CLIFF_COLORS)
    report["cliff"] = []
    cpu_typical = {(r["method"], r["size"]): r["cpu_ms_per_image"] for r in report["methods"]}
    for method in detector.METHODS:
        for size in SIZES:
            row = bench_method(method, clutter_scene(size), cliff_params, max(3, repeat // 3))
            key = (method, row["size"])
            row["times_typical"] = round(row["ms_per_image"] / typical[key], 1)
            row["times_typical_cpu"] = round(row["cpu_ms_per_image"] / cpu_typical[key], 1)
            photo = report["photos"][method].get(row["size"])
            if photo:
                row["times_typical_photo"] = round(row["ms_per_image"] / photo["ms_per_image"], 1)
            report["cliff"].append(row)
            log(
                f"  {method} cliff {row['size']}: {row['ms_per_image']:.0f} ms = {row['times_typical']}x the demo scene"
            )
    if batch is not None:
        log("  batch: drawing images and running tangle-viz eval (this takes a while) ...")
        report["batch"] = bench_batch(**batch)
    report["machine"]["load_average_after"] = [round(v, 2) for v in os.getloadavg()]
    return report


def markdown(report: dict) -> str:
    """The README table."""
    m = report["machine"]
    lines = [
        f"Machine: {m['cpu']}, {m['cores']} cores (shared; load average {m['load_average'][0]} at the start, "
        f"{m.get('load_average_after', ['?'])[0]} at the end), Python {m['python']}, numpy {m['numpy']}, "
        f"OpenCV {m['opencv']} with one thread. Wall time, median of {report['repeat']} runs, interleaved.",
        "",
    ]
    for method in dict.fromkeys(r["method"] for r in report["methods"]):
        stages = stages_of(method)
        head = ["method", "image"] + list(stages) + ["per image", "CPU per image"]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in (r for r in report["methods"] if r["method"] == method):
            st = r.get("stages_ms", {})
            cells = [r["method"], r["size"]] + [f"{st[s]:.1f}" if s in st else "–" for s in stages]
            lines.append(
                "| " + " | ".join(cells + [f"**{r['ms_per_image']:.1f}**", f"{r['cpu_ms_per_image']:.1f}"]) + " |"
            )
        lines.append("")
    lines.append(
        'Demo scene (`tangle_viz.scenes.draw.demo_scene`, three tubes, no colour filter). "CPU" is the'
        " process's own CPU time: on a shared machine the wall time also holds the waits for a core."
        f" C kernels: {'yes' if m.get('c_kernels') else 'no'}; freed memory kept"
        f" (`tangle_viz.memory`, as the command line runs): {'yes' if m.get('keep_freed_memory') else 'no'}."
    )
    for name, times in report.get("variants_640x480", {}).items():
        lines.append(
            f"- {name}, 640x480, in a process of its own: "
            + ", ".join(f"`{k}` {v:.1f} ms" for k, v in times.items())
            + "."
        )
    if "yardstick_ms" in report:
        y, target = report["yardstick_ms"], 20.0 / YARDSTICK_TARGETS_MS
        per = [f"`{r['method']}` {r['times_yardstick']}x" for r in report["methods"] if r["size"] == "640x480"]
        lines.append(
            f"- yardstick (issue 6's scale: the eight compass correlations and eight Otsu thresholds, plain"
            f" OpenCV, 640x480): {y:.1f} ms here, about {YARDSTICK_TARGETS_MS:.0f} ms where the targets were"
            f" set; per image {', '.join(per)} it (20 ms there is {target:.1f}x)."
        )
    lines.append("")
    lines.append(
        "Times in ms. "
        + "; ".join(
            f"{k}: 1280x720 takes {v}x the 640x480 time" for k, v in report["size_ratio_1280x720_to_640x480"].items()
        )
        + "."
    )
    ref = report["reference"]
    if ref:
        lines.append(
            f"The straightforward implementation (`paper_oracle`, window by window) takes "
            f"{ref['ms_per_image']:.0f} ms on the 640x480 image: {ref['times_slower_than_paper']}x the fast one"
            f" ({'the same' if ref.get('same_tangles') else '**not** the same'} tangles, within 1e-6 px and"
            f" degrees{'; bit for bit' if ref.get('same_tangles_bitwise') else ''})."
        )
    for rec in report["recordings"]:
        lines.append(
            f"Recording every intermediate result of the 640x480 image, `{rec['method']}`: "
            f"{rec['s_per_image']:.2f} s, {rec['mb']:.2f} MB."
        )
    for method, sizes in report.get("photos", {}).items():
        for size, ph in sizes.items():
            lines.append(
                f"`{method}` on synthetic photos ({ph['images']} at {size}, their strands' colours as the "
                f"filter): median {ph['ms_per_image']:.0f} ms per image (CPU {ph['cpu_ms_per_image']:.0f} ms)."
            )
    for r in report.get("real", []):
        lines.append(
            f"`{r['method']}` (no hints) on {r['set']} ({r['images']} at {r['size']}): median "
            f"{r['ms_per_image']:.0f} ms per image, {r['times_yardstick']}x the yardstick at that size "
            f"({r['yardstick_ms']:.1f} ms, timed in the same rounds); stages: "
            + ", ".join(f"{k} {v:.1f}" for k, v in r["stages_ms"].items())
            + " ms."
        )
    for c in report["cliff"]:
        lines.append(
            f"`{c['method']}`, cliff case ({c['size']}, colour filter passing most of a wood-grain floor): "
            f"{c['ms_per_image']:.0f} ms (CPU {c['cpu_ms_per_image']:.0f} ms): {c['times_typical']}x the demo "
            f"scene's time (CPU: {c['times_typical_cpu']}x), {c.get('times_typical_photo', '?')}x the synthetic "
            f"photos'; warning: "
            f'"{"; ".join(c["warnings"]) or "none"}".'
        )
    if report.get("batch"):
        lines += batch_lines(report["batch"])
    return "\n".join(lines) + "\n"


def batch_lines(b: dict) -> list[str]:
    """The README's lines for `bench_batch`'s report: the eval speed-up and the memory."""
    lines = []
    sp = b["speed"]
    jobs = [k for k in sp if k.startswith("jobs_") and k != "jobs_1"][0]
    each = sp.get("eval_wall_s_each", {})
    rounds = (
        (
            f" (medians of {sp['rounds']} runs each, in turn: {', '.join(map(str, each.get('jobs_1', [])))} s "
            f"and {', '.join(map(str, each.get(jobs, [])))} s)"
        )
        if sp.get("rounds", 1) > 1
        else ""
    )
    lines.append(
        f"`tangle-viz eval` on {sp['jobs_1']['images']} synthetic images: {sp['jobs_1']['eval_wall_s']} s "
        f"with one worker, {sp[jobs]['eval_wall_s']} s with {sp[jobs]['jobs']}{rounds}: {sp['speedup_eval_wall']}x "
        f"(cores kept busy: {sp['jobs_1']['cores_busy']} and {sp[jobs]['cores_busy']}; {sp[jobs]['jobs']} "
        f"busy processes got {' and '.join(map(str, sp['cores_free_for_the_workers']))} cores before and after)."
    )
    if "memory" in b:
        mem = b["memory"]
        small, large = mem["small"], mem["large"]
        lines.append(
            f"Peak resident memory (each process's own, VmHWM) of the main process, runs of "
            f"{small['images']} and {large['images']} images: {small['peak_rss_mb']} vs "
            f"{large['peak_rss_mb']} MB."
        )
        early = mem.get("in_run") or {}
        if early:
            lines.append(
                f"Within the {large['images']}-image run, after {early['images_done']} images vs at the "
                f"end: {early['peak_rss_mb']} vs {large['peak_rss_mb']} MB (main process, "
                f"{mem['in_run_rss_ratio']}x), {early['peak_worker_rss_mb']} vs "
                f"{large['peak_worker_rss_mb']} MB (largest worker, {mem['in_run_worker_rss_ratio']}x)."
            )
    return lines
