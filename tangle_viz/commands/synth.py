"""`tangle-viz synth OUT --n N --seed S`: write a synthetic data set (`tangle_viz.scenes.synth`)."""

from __future__ import annotations

import argparse
import os
import sys
import time

from tangle_viz import progress
from tangle_viz.commands.args import int_at_least
from tangle_viz.progress import Progress
from tangle_viz.scenes.synth import BACKGROUND_SETS, generate


class _OneLineParser(argparse.ArgumentParser):
    """Bad arguments: one line on stderr, exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def main(argv=None) -> int:
    """``tangle-viz synth OUT --n N --seed S``: write a synthetic data set to folder OUT."""
    parser = _OneLineParser(
        prog="tangle-viz synth",
        description="Write a TANGLED-100-like synthetic data set with exact crossing ground truth.",
    )
    parser.add_argument("out", metavar="OUT", help="output folder (created if missing)")
    parser.add_argument("--n", type=int_at_least(1), default=100, help="number of images (default 100)")
    parser.add_argument(
        "--seed", type=int_at_least(0), default=0, help="random seed; same seed, same files (default 0)"
    )
    parser.add_argument(
        "--backgrounds",
        choices=BACKGROUND_SETS,
        default="classic",
        help="classic: procedural floors (wood, tiles, cloth, grass...; default); photo: crops of "
        "photographs, printed patterns (checkerboards, splatter, stripes, foliage), cast shadows "
        "and distractors that are not wires (blobs, thin printed lines); needs scikit-image "
        "(pip install 'tangle-viz[photos]')",
    )
    shown = parser.add_mutually_exclusive_group()
    shown.add_argument(
        "--progress", action="store_true", default=None, help="a progress bar on stderr (default: only on a terminal)"
    )
    shown.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    parser.add_argument(
        "--knots",
        action="store_true",
        help="drawn knots and links instead (trefoil, overhand, figure-eight, a curl, linked and "
        "unlinked rings, a ring and a line, two lines), with Gauss codes and the verdict in the truth",
    )
    args = parser.parse_args(argv)
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        parser.error(f"OUT exists and is not a folder: {args.out}")
    if args.backgrounds == "photo":
        from tangle_viz.scenes import backgrounds as photo_bg

        if not photo_bg.available():
            parser.error("--backgrounds photo needs scikit-image: pip install 'tangle-viz[photos]'")
    t0 = time.perf_counter()
    bar = Progress(args.n, progress.wanted(args.progress), label="synth", unit="images")
    try:
        if args.knots:
            from tangle_viz.scenes import knots

            entries = knots.generate(args.out, args.n, args.seed)
        else:
            entries = generate(
                args.out, args.n, args.seed, progress=lambda i, entry: bar.update(i + 1), backgrounds=args.backgrounds
            )
    except OSError as e:
        bar.close()
        print(f"tangle-viz synth: error: {e.strerror or e}: {e.filename or args.out}", file=sys.stderr)
        return 1
    bar.close()
    n_cross = sum(e["crossings"] for e in entries)
    print(f"wrote {len(entries)} images with {n_cross} crossings to {args.out} in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
