"""The `strands` method's trace (`detector.strands.method`) as Rerun entities, all under
`strands/`: the wire mask, skeleton and junctions from the image's first step on, then the cues
of each crossing candidate, one step each. A small image's are at its working size
(`strands.method.working_size`): `strands` carries the scale back to the image's pixels."""

from __future__ import annotations

import math

import cv2
import numpy as np
import rerun as rr

from detector.strands.knots import DOUBT_MAX_CROSSINGS, DOUBT_MAX_FLIPS
from detector.strands.method import scaled_px
from tangle_viz.viz import style
from tangle_viz.viz.log import TraceLogger, binary_png


class StrandsLogger(TraceLogger):
    """The events of `detector.strands.method` (see `detector.trace`)."""

    # The mask, skeleton and junctions show from the image's first step on; the cues of
    # candidate i at step first_step + 1 + i (timeline `crossing` = i), so scrubbing `step`
    # walks the crossings one by one.
    _STRAND_COLORS = ((255, 140, 0), (0, 190, 255))  # strand A orange, strand B sky blue

    working_size = None  # (w, h) the stages ran at, where not the image's own (`on_working_size`)

    def on_working_size(self, width, height):
        """The stages run on the image enlarged to `width` x `height`: drawn shrunk back onto it."""
        self.working_size = (width, height)

    @property
    def _scale(self) -> tuple[float, float]:
        """(x, y): image px per px of the working size (1, 1 where the stages ran at the image's size)."""
        if self.working_size is None:
            return 1.0, 1.0
        return self.image_size[0] / self.working_size[0], self.image_size[1] / self.working_size[1]

    def on_strand_mask(
        self,
        mask,
        score,
        threshold,
        source,
        probability=None,
        agreement=None,
        added=None,
        separability=None,
        shadow=None,
    ):
        self._at_image_start()
        # every stage's entity in the image's pixels (the previous image's scale must not stay)
        self.rec.log("strands", rr.Transform3D(scale=[*self._scale, 1.0]))
        self.rec.log("strands/mask", binary_png(mask))
        # what this image does not compute is cleared: in a recording of several images the
        # previous image's would show on the `image` timeline
        if score is not None:
            self.rec.log("strands/score", rr.Image(score, color_model="L").compress(jpeg_quality=90))
        else:
            self.rec.log("strands/score", rr.Clear(recursive=False))
        if probability is not None:
            p = np.clip(probability * 255.0 + 0.5, 0, 255).astype(np.uint8)
            self.rec.log("strands/net_probability", rr.Image(p, color_model="L").compress(jpeg_quality=90))
        else:
            self.rec.log("strands/net_probability", rr.Clear(recursive=False))
        # the wire stage (`on_wires`, later at the same time) judges Otsu's and the colour filter's
        # masks only; until it logs, its tabs say why they are empty
        self.rec.log("strands/wires", rr.Clear(recursive=True))
        unjudged = {
            "net": "the wire network's mask is used as it is (its P(wire): the *wire network* tab)",
            "mask": "an external mask (`--mask`) is taken as it is",
        }.get(source, "the wire stage is off (`strands_min_wire_probability` 0)")
        self.rec.log(
            "strands/wires/summary",
            rr.TextDocument(
                f"### wire mask judged as wires\n\nnot on this image: {unjudged}. The wire stage judges "
                "Otsu's mask and the colour filter's, branch by branch.",
                media_type=rr.MediaType.MARKDOWN,
            ),
        )
        split = "" if separability is None else f", separability {separability:.2f}"
        otsu = f"Otsu threshold {threshold:.0f}{split} on the colour difference to the background (strands/score)"
        agreed = (
            ""
            if agreement is None
            else f"; {agreement:.0%} of Otsu's mask is near what the wire network takes for wire "
            "(strands/net_probability)"
        )
        if self._outline("strands/net_added", added, (60, 255, 60)):
            agreed += (
                f"; {np.count_nonzero(added) / added.size:.1%} of the image joined to it: wires the network sees that "
                "Otsu's mask misses (strands/net_added, outlined in green)"
            )
        if self._outline("strands/net_shadow", shadow, (190, 90, 255)):
            agreed += (
                f"; {np.count_nonzero(shadow) / shadow.size:.1%} of the image dropped from it: darker than the "
                "background in its colour where the network sees no wire, a wire's shadow (strands/net_shadow, "
                "outlined in violet)"
            )
        how = {
            "net": "the wire network's P(wire) (strands/net_probability): Otsu's mask did not look like wires "
            f"(threshold {threshold:.0f}{split})",
            "otsu": otsu,
            "color": otsu + ", narrowed to the --color colours",
            "mask": "external mask (--mask)",
        }.get(source, source)
        size = ""
        if self.working_size is not None:
            size = " (the image enlarged to {}x{}, as every stage here)".format(*self.working_size)
        self.rec.log(
            "strands/mask_info", rr.TextDocument(f"wire mask: {how}{agreed}; {mask.mean():.1%} of the image{size}")
        )

    def _outline(self, entity, m, color) -> bool:
        """Outline the regions of `m` (bool HxW or None) at `entity`, or clear it: were there any?"""
        if m is None or not m.any():
            self.rec.log(entity, rr.Clear(recursive=False))
            return False
        contours, _ = cv2.findContours(m.view(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        self.rec.log(
            entity,
            rr.LineStrips2D(
                [np.vstack([c[:, 0], c[:1, 0]]).astype(np.float32) + 0.5 for c in contours],
                colors=[color],
                radii=rr.Radius.ui_points(1.5),
            ),
        )
        return True

    def on_wires(self, mask, raw, tube, probability, regions, branches, kept_fraction, blob_fraction, warnings=()):
        """The wire mask judged as wires (detector/strands/wires.py): what was kept, P(wire) and
        the tube contrast of every branch, and each dropped region or branch with its reason."""
        self._at_image_start()
        self.rec.log("strands/wires/mask", binary_png(mask))
        self.rec.log("strands/wires/raw", binary_png(raw))
        if probability is not None:
            self.rec.log("strands/wires/probability", rr.Image((probability * 255).astype(np.uint8), color_model="L"))
        scaled = np.clip(tube * 4.0 + 128.0, 0, 255).astype(np.uint8)  # 128 = flat; brighter: a shaded tube
        self.rec.log("strands/wires/tube_contrast", rr.Image(scaled, color_model="L").compress(jpeg_quality=90))
        dropped = [b for b in branches if not b.kept]
        if dropped:
            self.rec.log(
                "strands/wires/dropped",
                rr.LineStrips2D(
                    [b.path.astype(np.float32) + 0.5 for b in dropped],
                    colors=[(255, 0, 200)],
                    radii=rr.Radius.ui_points(2.0),
                    labels=[b.why for b in dropped],
                    show_labels=False,
                ),
            )
        else:
            self.rec.log("strands/wires/dropped", rr.Clear(recursive=False))
        kept = [b for b in branches if b.kept]
        if kept:
            self.rec.log(
                "strands/wires/kept",
                rr.LineStrips2D(
                    [b.path.astype(np.float32) + 0.5 for b in kept],
                    colors=[(60, 230, 90)],
                    radii=rr.Radius.ui_points(1.0),
                    labels=[f"P(wire) {b.probability:.2f}, tube contrast {b.tube_contrast:.1f}" for b in kept],
                    show_labels=False,
                ),
            )
        else:
            self.rec.log("strands/wires/kept", rr.Clear(recursive=False))
        if regions:
            self.rec.log(
                "strands/wires/regions",
                rr.Boxes2D(
                    array=[[r["x"], r["y"], r["w"], r["h"]] for r in regions],
                    array_format=rr.Box2DFormat.XYWH,
                    colors=[(255, 80, 0)],
                    labels=[r["why"] for r in regions],
                ),
            )
        else:
            self.rec.log("strands/wires/regions", rr.Clear(recursive=False))
        k = self._scale[0]  # lengths in the image's pixels
        rows = "\n".join(
            f"| {i} | {int(b.length_px * k)} | {b.width_px * k:.1f} | {b.tube_contrast:.1f} | {b.probability:.2f} "
            f"| {b.why} |"
            for i, b in enumerate(dropped[:200])
        )
        text = (
            f"### wire mask judged as wires\n\nkept {kept_fraction:.0%} of what stands out from the background; "
            f"{blob_fraction:.0%} of it dropped as blobs or regions wider than a wire; "
            f"{len(kept)} branches kept, {len(dropped)} dropped, {len(regions)} regions dropped.\n\n"
            + "".join(f"**warning**: {w_}\n\n" for w_ in warnings)
            + (
                ""
                if self.working_size is None
                else "Lengths and widths in the image's pixels; the reasons' at the working size (enlarged).\n\n"
            )
            + "| dropped | length px | width px | tube contrast | P(wire) | why |\n|---|---|---|---|---|---|\n"
            + rows
        )
        self.rec.log("strands/wires/summary", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN))

    def on_strands(self, strands, groups, tangles, gaps=(), dropped=(), lines=()):
        log_knots(self, strands, groups, tangles, gaps, dropped, lines)

    def on_skeleton(self, skeleton, junctions, endpoints, width, bridges=()):
        self._at_image_start()
        if bridges:
            self.rec.log(
                "strands/skeleton/bridges",
                rr.LineStrips2D(
                    [[[x0 + 0.5, y0 + 0.5], [x1 + 0.5, y1 + 0.5]] for x0, y0, x1, y1 in bridges],
                    colors=[(255, 0, 255)],
                    radii=rr.Radius.ui_points(2.0),
                    labels=["gap bridged"] * len(bridges),
                    show_labels=False,  # on hover: drawn, it covered the tangles' labels beside it
                ),
            )
        else:
            self.rec.log("strands/skeleton/bridges", rr.Clear(recursive=False))
        self.rec.log("strands/skeleton", binary_png(skeleton))
        self.rec.log(
            "strands/skeleton/junction_pixels",
            rr.Points2D(
                np.asarray(junctions, np.float32) + 0.5, colors=[(255, 60, 60)], radii=rr.Radius.ui_points(1.5)
            ),
        )
        self.rec.log(
            "strands/skeleton/ends",
            rr.Points2D(
                np.asarray(endpoints, np.float32) + 0.5, colors=[(120, 255, 120)], radii=rr.Radius.ui_points(3.0)
            ),
        )
        at = "" if self.working_size is None else f" ({width:.1f} px at the working size)"
        self.rec.log(
            "strands/skeleton/width",
            rr.TextDocument(f"median tube width {width * self._scale[0]:.1f} px{at}"),
        )

    def on_junctions(self, clusters, degrees, candidates, rejected, bands=(), tees=()):
        self._at_image_start()
        self.rec.log(
            "strands/junctions/clusters",
            rr.Points2D(
                np.asarray(clusters, np.float32).reshape(-1, 2) + 0.5,
                colors=[(255, 60, 60)],
                radii=rr.Radius.ui_points(4.0),
                labels=[f"{d} branches" for d in degrees],
                show_labels=False,
            ),
        )  # one per junction would cover the picture; hover or select to read
        if candidates:
            self.rec.log(
                "strands/junctions/candidates",
                rr.Points2D(
                    [[c.x + 0.5, c.y + 0.5] for c in candidates],
                    colors=[style.CROSSHAIR],
                    radii=rr.Radius.ui_points(5.0),
                    labels=[f"#{i}: {c.angle_deg:.0f} deg" for i, c in enumerate(candidates)],
                    show_labels=False,
                ),
            )  # the tangle's label sits on the same spot; hover or select to read
            strips, colors = [], []
            for c in candidates:
                for k, s in enumerate(c.strands):
                    for ai in s.arms:
                        strips.append(c.arms[ai].points.astype(np.float32) + 0.5)
                        colors.append(self._STRAND_COLORS[k])
            self.rec.log(
                "strands/junctions/arms", rr.LineStrips2D(strips, colors=colors, radii=rr.Radius.ui_points(2.0))
            )
        else:
            self.rec.log("strands/junctions/candidates", rr.Clear(recursive=False))
            self.rec.log("strands/junctions/arms", rr.Clear(recursive=False))
        if rejected:
            self.rec.log(
                "strands/junctions/rejected",
                rr.Points2D(
                    [[r["x"] + 0.5, r["y"] + 0.5] for r in rejected],
                    colors=[(200, 0, 255)],
                    radii=rr.Radius.ui_points(5.0),
                    labels=[r["why"] for r in rejected],
                    show_labels=False,
                ),
            )  # on hover: drawn, the reasons covered the tangles' labels where crossings crowd
        else:
            self.rec.log("strands/junctions/rejected", rr.Clear(recursive=False))
        # 3-way junctions whose widest arm holds two wires (detector/strands/bands.py)
        self._verdicts(
            "strands/junctions/bands",
            bands,
            lambda b: (
                f"shared band: a crossing (colours swap sides: {b.swap:.2f}; "
                f"crossing_confidence {b.crossing_confidence:.2f})"
            ),
            "shared band",
        )
        # 3-way junctions where the wire below is lost on one side (detector/strands/tees.py)
        colors = self._verdicts(
            "strands/junctions/tees",
            tees,
            lambda t: (
                "T-junction: a crossing, the wire below lost on one side (crossing_confidence "
                f"{t.crossing_confidence:.2f})"
            ),
            "T-junction",
        )
        if tees:
            self.rec.log(
                "strands/junctions/tees/sought",
                rr.LineStrips2D(
                    [np.asarray(t.sought, np.float32) + 0.5 for t in tees],
                    colors=colors,
                    radii=rr.Radius.ui_points(1.5),
                ),
            )  # where the lost wire was looked for, beyond the wire that runs on
        else:
            self.rec.log("strands/junctions/tees/sought", rr.Clear(recursive=False))

    def _verdicts(self, path, judged, kept_label, name):
        """Points of judged junctions at `path`: green the kept (labelled by `kept_label`), grey the
        others (labelled with why); cleared when there are none. Returns their colours."""
        colors = [(60, 255, 60) if j.kept else (150, 150, 150) for j in judged]
        if not judged:
            self.rec.log(path, rr.Clear(recursive=False))
            return colors
        self.rec.log(
            path,
            rr.Points2D(
                [[j.x + 0.5, j.y + 0.5] for j in judged],
                colors=colors,
                radii=rr.Radius.ui_points(5.0),
                labels=[kept_label(j) if j.kept else f"{name}: {j.why}" for j in judged],
                show_labels=False,
            ),
        )
        return colors

    def on_cues(
        self,
        index,
        candidate,
        cues,
        features,
        probability,
        over,
        crossing_features=None,
        crossing_confidence=None,
        kept=True,
        weights=None,
        tangle=None,
        line=False,
    ):
        from detector.strands.combine import WEIGHTS

        weights = WEIGHTS if weights is None else weights  # the weights the method used

        self.step += 1
        self._at()
        self.rec.set_time("crossing", sequence=index)
        base = "strands/cues"
        self.rec.log(base, rr.Clear(recursive=True))
        c = candidate
        axes = []
        for k, s in enumerate(c.strands):
            reach = 2.5 * (c.strands[1 - k].radius + s.radius) + 10.0
            axes.append(s.point(np.linspace(c.u[k] - reach, c.u[k] + reach, 40)).astype(np.float32) + 0.5)
        names = [f"A{' (on top)' if over == 0 else ''}", f"B{' (on top)' if over == 1 else ''}"]
        self.rec.log(
            f"{base}/axes",
            rr.LineStrips2D(
                axes,
                colors=list(self._STRAND_COLORS),
                labels=names,
                radii=[rr.Radius.ui_points(3.0 if over == k else 1.0) for k in (0, 1)],
            ),
        )
        core = cues.get("core_shading")
        if core is not None and "points" in core.detail:
            self.rec.log(
                f"{base}/core",
                rr.Points2D(
                    np.asarray(core.detail["points"], np.float32) + 0.5,
                    colors=[(255, 255, 255, 90)],
                    radii=rr.Radius.ui_points(1.0),
                ),
            )
        rows, z = [], 0.0
        for name, cue in cues.items():
            f = features.get(name, 0.0)
            w = weights.get(name, 0.0)
            if w == 0.0:  # a weight of 0 is a cue not asked (`combine.cue_weights`): no score to plot
                rows.append(f"| {name} | {cue.detail.get('why', 'not asked')} | | 0 | |")
                continue
            z += w * f
            rows.append(f"| {name} | {cue.score:+.3f} | {f:+.3f} | {w:.2f} | {w * f:+.2f} |")
            self.rec.log(f"plots/strands/{name}", rr.Scalars(f))
        self.rec.log("plots/strands/probability_a_on_top", rr.Scalars(probability))
        if crossing_confidence is not None:
            self.rec.log("plots/strands/crossing_confidence", rr.Scalars(crossing_confidence))
        top = "A" if over == 0 else "B"
        x, y = scaled_px(c.x, c.y, *self._scale)  # in the image's pixels, as the JSON's
        if tangle is not None:  # numbered as the overlay's labels and `detect --draw`
            became = f"reported as **tangle {tangle + 1}** (JSON index {tangle})"
        elif not kept:
            became = "not reported: below min_crossing_confidence"
        elif line:
            became = "not reported: a strand through it is a thin line, not a wire (strands_thin_strand_confidence)"
        else:
            became = "not reported: the same crossing as a tangle of higher crossing confidence"
        head = (
            f"### candidate #{index} at ({x:.1f}, {y:.1f}), {c.angle_deg:.0f} deg: {became}\n\n"
            f"P(A on top) = {probability:.3f}: strand **{top}** on top "
            f"(confidence {max(probability, 1 - probability):.3f}). Score > 0 favours A.\n\n"
            "| cue | score | clipped | weight | weight x clipped |\n|---|---|---|---|---|\n"
        )
        tail = ""
        if crossing_confidence is not None:
            tail = (
                f"\n\n**crossing confidence** P(real crossing) = {crossing_confidence:.3f}"
                f"{'' if kept else ': below min_crossing_confidence'}\n\n"
                "| measurement | value |\n|---|---|\n"
                + "\n".join(f"| {k} | {v:.3f} |" for k, v in (crossing_features or {}).items())
            )
        self.rec.log(
            f"{base}/summary",
            rr.TextDocument(head + "\n".join(rows) + f"\n\nsum: {z:+.2f}" + tail, media_type=rr.MediaType.MARKDOWN),
        )
        self.rec.log(
            "decisions",
            rr.TextLog(
                f"strands candidate #{index} ({x:.1f}, {y:.1f}), {became.replace('**', '')}: "
                f"{top} on top, P(A)={probability:.3f}; " + ", ".join(f"{k} {v:+.2f}" for k, v in features.items()),
                level="INFO",
            ),
        )


def _strand_color(sid: int):
    return style.STRAND_COLORS[sid % len(style.STRAND_COLORS)]


def knots_summary(strands, groups, tangles, dropped=(), off=()) -> str:
    """The knot diagram as markdown: per group its strands' Gauss codes, the moves, the verdict
    and why, and the plan; the strands not reported and why, and the tangles `off` (dicts x, y,
    wire_confidence, width_ratio) not reported for a thin line through them."""
    lines = ["# strands, knot diagram and plan", ""]
    if off:
        lines += [
            f"{len(off)} tangle{'s' if len(off) != 1 else ''} not reported (grey rings on the overlay): a strand "
            "through each is thinner than the tube and its wire_confidence below strands_thin_strand_confidence, "
            "a printed line rather than a wire.",
            "",
            "| x | y | the line's wire_confidence | width / tube |",
            "|---|---|---|---|",
        ]
        lines += [f"| {d['x']:.0f} | {d['y']:.0f} | {d['wire_confidence']:.2f} | {d['width_ratio']:.2f} |" for d in off]
        lines.append("")
    if dropped:
        lines += [
            f"{len(dropped)} traced strand{'s' if len(dropped) != 1 else ''} not reported (black on the overlay): "
            "each crosses nothing and its wire_confidence, from P(wire) along it, its length in tube widths "
            "and its width against the tube's, is below strands_min_strand_confidence.",
            "",
            "| length px | wire_confidence | P(wire) | length / width | width / tube |",
            "|---|---|---|---|---|",
        ]
        for s in dropped:
            f = s.features
            lines.append(
                f"| {s.length_px:.0f} | {s.wire_confidence:.2f} | {f['p_wire']:.2f} | "
                f"{math.exp(f['log_widths']):.1f} | {f['width_ratio']:.2f} |"
            )
        lines.append("")
    if not strands:
        return "\n".join(lines + ["no strand traced"])
    lines += [
        f"{len(strands)} strand{'s' if len(strands) != 1 else ''}, "
        f"{len(tangles)} tangle{'s' if len(tangles) != 1 else ''}. "
        "Gauss code: the tangles a strand passes "
        "from its first end, O on top, U below. Crossing k is the JSON's tangle index k, labelled "
        "`tangle k+1` on the overlay.",
        "",
    ]
    for gi, g in enumerate(groups):
        why = {
            "free": "it crosses nothing",
            "unknotted": "the moves below remove every crossing",
            "knotted": f"{g.reduced_crossings} crossings are left that no move removes",
            "unknown": f"{g.crossings} crossings are too many to reduce",
        }[g.verdict]
        name = f" ({g.knot})" if g.knot else ""
        lines += [
            f"## group {gi}: strands {', '.join(map(str, g.strands))}: **{g.verdict}**{name}",
            "",
            f"{g.crossings} crossings, {g.reduced_crossings} after the moves: {why}.",
            "",
            "| strand | closed | Gauss code | after the moves |",
            "|---|---|---|---|",
        ]
        by_id = {s.id: s for s in strands}
        for sid in g.strands:
            lines.append(
                f"| {sid} | {'loop' if by_id[sid].closed else 'open'} | `{g.gauss[sid] or '-'}` | "
                f"`{g.reduced[sid] or '-'}` |"
            )
        if g.doubtful:
            lines.append("")
        for c, p, v, k in g.doubtful:
            if v is None:  # not flipped (`knots.DOUBT_MAX_CROSSINGS`, `DOUBT_MAX_FLIPS`)
                why = (
                    f"{g.crossings} crossings are too many to flip each"
                    if g.crossings > DOUBT_MAX_CROSSINGS
                    else f"the image's first {DOUBT_MAX_FLIPS} flips are spent"
                )
                lines.append(f"- crossing {c}: on top with confidence {p:.2f} only (not flipped: {why}).")
                continue
            same = (v, k) == (g.verdict, g.knot)
            lines.append(
                "- "
                f"crossing {c}: on top with confidence {p:.2f} only; the other way round the group would be "
                f"{v}{f' ({k})' if k else ''}{' too' if same else ': **the verdict hangs on it**'}."
            )
        if g.moves:
            lines += ["", "| move | kind | removes | strands |", "|---|---|---|---|"]
            lines += [
                f"| {k + 1} | {m.kind} | {', '.join(map(str, m.crossings))} | {', '.join(map(str, m.strands))} |"
                for k, m in enumerate(g.moves)
            ]
        if g.plan:
            lines += ["", "plan (what to pull first):", ""]
            lines += [
                f"{k + 1}. strand {m.strand}, end {m.end} at ({m.at[0]:.0f}, {m.at[1]:.0f}): "
                f"{'lift it' if m.over else 'pull it out from under'} back past crossing {m.crossing} "
                f"({m.pull_px:.0f} px)"
                for k, m in enumerate(g.plan)
            ]
        elif g.crossings:
            lines += ["", "plan: none (no free end reaches a crossing: closed loops)"]
        lines.append("")
    return "\n".join(lines)


def log_knots(logger, strands, groups, tangles, gaps, dropped=(), lines=()) -> None:
    """`knots/...`: the strands coloured by id with their ids, ends and direction, the crossing
    numbers, the strands not reported (`knots/dropped`, black, with their wire_confidence), the
    tangles not reported for a printed line through them (`knots/lines`, grey rings), the knot
    diagram's summary, the plan as arrows, and on the `reduction` timeline each move with the
    crossings it removes."""
    rec = logger.rec
    logger._at_image_start()
    rec.log("knots", rr.Clear(recursive=True))
    if strands:
        rec.log(
            "knots/strands",
            rr.LineStrips2D(
                [s.points.astype(np.float32) + 0.5 for s in strands],
                colors=[_strand_color(s.id) for s in strands],
                radii=rr.Radius.ui_points(1.0),  # thin: the tubes under them stay visible
                labels=[f"strand {s.id}{' (loop)' if s.closed else ''}" for s in strands],
            ),
        )
        origins, vectors, colors = [], [], []
        for s in strands:  # direction: arrows at a quarter, half and three quarters of the way
            n = len(s.points)
            for f in (0.25, 0.5, 0.75):
                i = min(int(f * (n - 1)), n - 2)
                j = min(i + 3, n - 1)
                origins.append(s.points[i] + 0.5)
                vectors.append(s.points[j] - s.points[i])
                colors.append(_strand_color(s.id))
        rec.log("knots/direction", rr.Arrows2D(origins=origins, vectors=vectors, colors=colors))
        ends = [(s.id, k, e) for s in strands for k, e in enumerate(s.ends)]
        if ends:
            rec.log(
                "knots/ends",
                rr.Points2D(
                    [[e[0] + 0.5, e[1] + 0.5] for _, _, e in ends],
                    colors=[_strand_color(sid) for sid, _, _ in ends],
                    radii=rr.Radius.ui_points(5.0),
                    labels=[f"{sid}.{'first' if k == 0 else 'last'}" for sid, k, _ in ends],
                ),
            )
    if tangles:
        rec.log(
            "knots/crossings",
            rr.Points2D(
                [[t.x + 0.5, t.y + 0.5] for t in tangles],
                colors=[style.CROSSHAIR],
                radii=rr.Radius.ui_points(4.0),
                labels=[
                    f"{i}: {t.over_strand} over {t.under_strand}" if t.over_strand is not None else f"{i}: untraced"
                    for i, t in enumerate(tangles)
                ],
            ),
        )
    if gaps:
        rec.log(
            "knots/gaps",
            rr.LineStrips2D(
                [[[x0 + 0.5, y0 + 0.5], [x1 + 0.5, y1 + 0.5]] for x0, y0, x1, y1 in gaps],
                colors=[(255, 255, 255)],
                radii=rr.Radius.ui_points(1.0),
                labels=["gap jumped"] * len(gaps),
                show_labels=False,
            ),
        )
    if dropped:
        rec.log(
            "knots/dropped",
            rr.LineStrips2D(
                [s.points.astype(np.float32) + 0.5 for s in dropped],
                colors=[style.DROPPED],
                radii=rr.Radius.ui_points(1.5),
                labels=[f"not reported: wire_confidence {s.wire_confidence:.2f}" for s in dropped],
            ),
        )
    if lines:
        rec.log(
            "knots/lines",
            rr.Points2D(
                [[d["x"] + 0.5, d["y"] + 0.5] for d in lines],
                colors=[style.LINE_TANGLE],
                radii=rr.Radius.ui_points(6.0),
                labels=[
                    f"not reported: a thin line crosses here (wire_confidence {d['wire_confidence']:.2f}, "
                    f"{d['width_ratio']:.2f} tube widths)"
                    for d in lines
                ],
                show_labels=False,  # on hover: grey on a light floor it was hard to read, and long
            ),
        )
    plan = [(gi, m) for gi, g in enumerate(groups) for m in g.plan]
    if plan:
        rec.log(
            "knots/plan",
            rr.Arrows2D(
                origins=[[m.at[0] + 0.5, m.at[1] + 0.5] for _, m in plan],
                vectors=[[m.to[0] - m.at[0], m.to[1] - m.at[1]] for _, m in plan],
                colors=[style.PLAN],
                radii=rr.Radius.ui_points(2.0),
                labels=[
                    f"{k + 1}: {'lift' if m.over else 'pull out'} strand {m.strand} "
                    f"({'first' if m.end == 0 else 'last'} end) past crossing {m.crossing}"
                    for k, (_, m) in enumerate(plan)
                ],
            ),
        )
    rec.log(
        "knots/summary",
        rr.TextDocument(knots_summary(strands, groups, tangles, dropped, lines), media_type=rr.MediaType.MARKDOWN),
    )
    _log_reduction(logger, groups, tangles)


def _log_reduction(logger, groups, tangles) -> None:
    """Timeline `reduction`: 0 = the whole diagram, then one sequence number per move of every
    group in turn; `knots/reduction/left` the crossings still there, `removed` those the move took,
    `step` what it was."""
    rec = logger.rec
    xy = {i: [t.x + 0.5, t.y + 0.5] for i, t in enumerate(tangles)}
    left = {c for g in groups for code in g.gauss.values() for c in _crossings_of(code)}
    k = 0

    def at(seq):
        rec.set_time("image", sequence=logger.image_index)
        rec.set_time("step", sequence=logger.first_step)
        rec.set_time("reduction", sequence=seq)

    def show(removed, text):
        on = sorted(c for c in left if c in xy)
        rec.log(
            "knots/reduction/left",
            rr.Points2D([xy[c] for c in on], colors=[style.CROSSHAIR], radii=rr.Radius.ui_points(6.0), labels=on)
            if on
            else rr.Clear(recursive=False),
        )
        gone = [c for c in removed if c in xy]
        rec.log(
            "knots/reduction/removed",
            rr.Points2D([xy[c] for c in gone], colors=[style.REMOVED], radii=rr.Radius.ui_points(9.0), labels=gone)
            if gone
            else rr.Clear(recursive=False),
        )
        rec.log("knots/reduction/step", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN))

    rec.reset_time()
    at(0)
    show([], f"the diagram: {len(left)} crossings")
    for gi, g in enumerate(groups):
        for m in g.moves:
            k += 1
            at(k)
            left -= set(m.crossings)
            codes = "; ".join(f"{s}: `{c or '-'}`" for s, c in m.gauss_after.items())
            show(
                list(m.crossings),
                f"group {gi}, move {k}: **{m.kind}** removes crossings {', '.join(map(str, m.crossings))} "
                f"(strands {', '.join(map(str, m.strands))}). After it: {codes}",
            )
    k += 1
    at(k)
    verdicts = ", ".join(f"group {gi}: {g.verdict}{f' ({g.knot})' if g.knot else ''}" for gi, g in enumerate(groups))
    show([], f"done: {len(left)} crossings left. {verdicts or 'no strand'}")


def _crossings_of(code: str) -> list[int]:
    return [int(tok[1:]) for tok in code.split()]
