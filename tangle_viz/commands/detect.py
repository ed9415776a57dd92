"""`tangle-viz detect IMAGE [IMAGE ...]`: tangles as JSON Lines, optionally drawn as pictures and
recorded to Rerun. The loop and the output paths live in `tangle_viz.batch`."""

from __future__ import annotations

import os
import sys

from tangle_viz import batch
from tangle_viz.commands.args import Parser, add_params_options, method_name
from tangle_viz.config import build_params
from tangle_viz.errors import UsageError

DEFAULT_BIND = "127.0.0.1"  # servers listen on this machine only unless told otherwise


def parser() -> Parser:
    p = Parser(prog="tangle-viz detect", description="Find the tangles in images (Parmar's method and beyond).")
    p.add_argument("images", nargs="+", metavar="IMAGE")
    add_params_options(
        p,
        mask_help="binary mask image (non-zero = wire) instead of colours: one FILE for every image, or a "
        "pattern relative to each image, e.g. '{stem}_mask.png' for photo.jpg -> photo_mask.png",
    )
    p.add_argument("--json", default="-", metavar="PATH|-", help="where the JSON Lines go (default: stdout)")
    p.add_argument(
        "--draw",
        metavar="PATH",
        help="the result drawn on the image (PNG or JPEG): a file for one image; for several a folder "
        "(FOLDER/<stem>.png) or a pattern such as 'drawn/{stem}.jpg'",
    )
    p.add_argument(
        "--write-mask",
        metavar="PATH",
        help="the wire mask the method found (PNG, 255 = wire), to correct and give back with --mask: "
        "a file for one image; for several a pattern beside each image, as --mask reads it, e.g. "
        "'{stem}_mask.png' (strands method only)",
    )
    shown = p.add_mutually_exclusive_group()
    shown.add_argument(
        "--progress",
        action="store_true",
        default=None,
        help="a progress bar and a one-line summary per image on stderr (default: only on a terminal)",
    )
    shown.add_argument("--no-progress", dest="progress", action="store_false", help="neither, even on a terminal")
    out = p.add_argument_group("recording (Rerun)")
    out.add_argument("--save", metavar="FILE.rrd", help="write one recording holding every image")
    out.add_argument("--record", action="store_true", help="write recordings/<image name>.rrd for each image")
    out.add_argument("--serve", action="store_true", help="serve live in the bundled web viewer and print the URL")
    out.add_argument("--spawn", action="store_true", help="open the native viewer (needs a display)")
    out.add_argument(
        "--connect", metavar="URL", help="stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy"
    )
    out.add_argument(
        "--bind",
        default=DEFAULT_BIND,
        help="address --serve binds (default: %(default)s; anything else is reachable from the network)",
    )
    return p


def main(argv) -> int:
    args = parser().parse_args(argv)
    _check_bind(args)
    params = build_params(args.config, args.set, args.color)
    method = method_name(args.method)
    masks = batch.MaskSource("--mask", args.mask, params.max_megapixels)
    pictures = batch.picture_targets("--draw", args.draw, args.images) if args.draw else None
    wire_masks = None
    if args.write_mask:
        if method == "paper":
            raise UsageError("--write-mask: the strands method's wire mask; Parmar's method (--method paper) has none")
        wire_masks = batch.mask_targets("--write-mask", args.write_mask, args.images)
        for image, target in zip(args.images, wire_masks):
            given = masks.path_for(image)
            if given is not None and os.path.abspath(given) == os.path.abspath(target):
                raise UsageError(f"--write-mask {target}: would overwrite the --mask it reads")
    if args.json != "-":
        batch.check_output(args.json, "--json")
    if args.save:
        batch.check_output(args.save, "--save")
    sinks = None
    if args.save or args.record or args.serve or args.spawn or args.connect:
        from tangle_viz.viz import stream as recording  # rerun is imported only when a recording is wanted

        sinks = recording.sinks_from_args(args, params, method)
    return batch.run(
        args.images,
        params,
        method,
        json_to=args.json,
        sinks=sinks,
        masks=masks,
        pictures=pictures,
        wire_masks=wire_masks,
        show=args.progress,
    )


def _check_bind(args) -> None:
    """Serving on anything but loopback exposes the recording: only on request, and said aloud."""
    if args.bind == DEFAULT_BIND:
        return
    if not args.serve:
        raise UsageError(f"--bind {args.bind}: only used with --serve")
    from tangle_viz.viz.webview import is_loopback

    if not is_loopback(args.bind):
        print(
            f"tangle-viz detect: warning: --bind {args.bind}: the live viewer will be reachable from "
            "other machines, not only this one",
            file=sys.stderr,
        )
