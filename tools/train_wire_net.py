"""Train the strands method's wire network (`detector/strands/wire_net.onnx`) on synthetic scenes.

    pip install -e '.[train]'          # torch and onnx: for training only
    tangle-viz synth data/train_photo --n 400 --seed 3 --backgrounds photo
    tangle-viz synth data/train_classic --n 60 --seed 5
    python tools/train_wire_net.py data/train_photo data/train_classic

The data: every image of the folders (their `*_label.png`: wire pixels are labelled > 0) at the
network's working size (`detector.strands.net.working_scale`), random crops with flips, quarter
turns, a gain, the hue turned and the saturation scaled, and half of them blurred (real tubes
look like none of the drawn ones: issue 16, round 22). Seeds 3 and 5 are training data only: the
development sets are seeds 1 and 11 (photo backgrounds) and 7 (classic), the results' sets are
seeds 2 (photo backgrounds) and 0 (classic), the mbest photographs are never seen. Fixed seed,
one thread: the same data give the same weights on the same torch and machine. The committed
weights: these defaults (45000 steps of 8 crops of 128 px, hue +-20 deg, saturation x 0.6-1.4,
blur sigma 0.3-1.2 on half; 96 minutes on one core of a machine running another training), torch
2.13 CPU, the scenes of the two `synth` commands above; loss 0.188 at the end. `--hue 0
--saturation 0 --blur 0` is round 11's recipe (loss 0.169), which gave the committed ONNX bytes
when run again (twice in round 10, once in round 11). Another machine sums floats in another
order inside torch's kernels and gives other weights: round 9's network, trained elsewhere, could
not be reproduced (docs/evaluation.md, rounds 9 and 10), and training runs spread over several
points of development F1.

The network (`detector.strands.net`) is written to ONNX by hand from its weights (no exporter
needed) and checked against torch's own output before it is saved.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import cv2
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from detector.strands.net import CONVS, GRAPH, MULTIPLE, onnx_model, working_size  # noqa: E402


def load(folders):
    images, labels = [], []
    for folder in folders:
        with open(os.path.join(folder, "dataset.json")) as f:
            entries = json.load(f)["images"]
        for e in entries:
            img = cv2.imread(os.path.join(folder, e["image"]), cv2.IMREAD_COLOR)
            lab = cv2.imread(os.path.join(folder, e["label"]), cv2.IMREAD_UNCHANGED)
            size = working_size(img.shape)
            images.append(cv2.resize(img, size, interpolation=cv2.INTER_AREA))
            wire = (lab > 0).astype(np.float32) if lab.ndim == 2 else (lab.max(axis=2) > 0).astype(np.float32)
            labels.append(cv2.resize(wire, size, interpolation=cv2.INTER_AREA))
    return images, labels


def batches(images, labels, rng, n, crop, hue=0.0, saturation=0.0, blur=0.0):
    """Random crops of `crop` px (a multiple of MULTIPLE) from regions 0.75-1.33 times as large
    (wires of other widths than the scenes draw), turned, flipped, with a gain and an offset.
    The crop's hue turned by up to `hue` degrees either way, its saturation scaled by 1 -+
    `saturation`, and half the crops blurred with a sigma of up to `blur` working pixels (`hue` and
    `saturation` both 0, or `blur` 0: not done, and no random number drawn for it)."""
    while True:
        xs, ys = [], []
        for _ in range(n):
            i = int(rng.integers(len(images)))
            img, lab = images[i], labels[i]
            h, w = lab.shape
            src = min(int(round(crop * rng.uniform(0.75, 1.33))), h, w)
            y0, x0 = int(rng.integers(0, h - src + 1)), int(rng.integers(0, w - src + 1))
            x = cv2.resize(img[y0 : y0 + src, x0 : x0 + src], (crop, crop), interpolation=cv2.INTER_AREA)
            y = cv2.resize(lab[y0 : y0 + src, x0 : x0 + src], (crop, crop), interpolation=cv2.INTER_AREA)
            if hue or saturation:
                hsv = cv2.cvtColor(x, cv2.COLOR_BGR2HSV_FULL).astype(np.float32)
                hsv[..., 0] += rng.uniform(-hue, hue) * 256 / 360
                hsv[..., 1] = np.clip(hsv[..., 1] * rng.uniform(1 - saturation, 1 + saturation), 0, 255)
                x = cv2.cvtColor((hsv.round() % 256).astype(np.uint8), cv2.COLOR_HSV2BGR_FULL)  # the hue turns round
            if blur and rng.random() < 0.5:
                x = cv2.GaussianBlur(x, (0, 0), rng.uniform(0.3, blur))
            x = x.astype(np.float32) / 255.0 - 0.5
            x = x * rng.uniform(0.7, 1.3) + rng.uniform(-0.15, 0.15)
            k = int(rng.integers(4))
            x, y = np.rot90(x, k), np.rot90(y, k)
            if rng.integers(2):
                x, y = x[:, ::-1], y[:, ::-1]
            xs.append(np.ascontiguousarray(x.transpose(2, 0, 1)))
            ys.append(np.ascontiguousarray(y)[None])
        yield np.stack(xs), np.stack(ys)


def build(torch):
    """GRAPH as a torch module; forward gives the logits (the sigmoid is in the loss)."""
    nn = torch.nn

    class Net(nn.Module):
        def __init__(self):
            super().__init__()
            self.convs = nn.ModuleDict(
                {
                    name: nn.Conv2d(cin, cout, k, stride=stride, padding=dil * (k // 2), dilation=dil)
                    for _, name, _, cin, cout, k, stride, dil, _ in CONVS
                }
            )

        def forward(self, x):
            out = {"input": x}
            for op in GRAPH:
                kind, name = op[:2]
                if kind == "conv":
                    y, relu = self.convs[name](out[op[2]]), op[-1]
                elif kind == "up":
                    y, relu = nn.functional.interpolate(out[op[2]], scale_factor=2, mode="nearest"), False
                else:
                    y, relu = out[op[2]] + out[op[3]], op[-1]
                out[name] = torch.relu(y) if relu else y
            return out[GRAPH[-1][1]]

    return Net()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folders", nargs="+")
    ap.add_argument("--steps", type=int, default=45000)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--crop", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hue", type=float, default=20.0, help="turn each crop's hue by up to this many degrees")
    ap.add_argument("--saturation", type=float, default=0.4, help="scale each crop's saturation by 1 -+ this")
    ap.add_argument("--blur", type=float, default=1.2, help="blur half the crops, sigma up to this (working px)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (the same weights only with the same number)")
    here = os.path.dirname(__file__)
    ap.add_argument("--out", default=os.path.join(here, "..", "detector", "strands", "wire_net.onnx"))
    args = ap.parse_args()
    assert args.crop % MULTIPLE == 0, f"--crop must be a multiple of {MULTIPLE}"
    import torch

    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    images, labels = load(args.folders)
    print(f"{len(images)} images", flush=True)
    net = build(torch)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=3e-3, total_steps=args.steps, pct_start=0.1)
    data = batches(images, labels, rng, args.batch, args.crop, args.hue, args.saturation, args.blur)
    t0, run = time.time(), 0.0
    for step in range(args.steps):
        x, y = next(data)
        x, y = torch.from_numpy(x), torch.from_numpy(y)
        logits = net(x)
        p = torch.sigmoid(logits)
        bce = torch.nn.functional.binary_cross_entropy_with_logits(logits, y)
        dice = 1 - (2 * (p * y).sum() + 1) / (p.sum() + y.sum() + 1)
        loss = bce + dice
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        run = 0.98 * run + 0.02 * loss.item() if step else loss.item()
        if step % 100 == 0 or step == args.steps - 1:
            print(f"step {step} loss {run:.4f} ({time.time() - t0:.0f} s)", flush=True)
    weights = {name: (c.weight.detach().numpy(), c.bias.detach().numpy()) for name, c in net.convs.items()}
    model = onnx_model(weights)
    # check: OpenCV's reading of the file gives torch's output
    x = (images[0].astype(np.float32) / 255.0 - 0.5).transpose(2, 0, 1)[None].copy()  # a whole working image
    with torch.no_grad():
        want = torch.sigmoid(net(torch.from_numpy(x))).numpy()
    tmp = args.out + ".check"
    with open(tmp, "wb") as f:
        f.write(model.SerializeToString())
    cvnet = cv2.dnn.readNetFromONNX(tmp)
    os.remove(tmp)
    cvnet.setInput(x)
    got = cvnet.forward()
    err = float(np.abs(got - want).max())
    print(f"OpenCV vs torch: max difference {err:.2e}")
    assert err < 1e-4, err
    with open(args.out, "wb") as f:
        f.write(model.SerializeToString())
    print(f"wrote {args.out} ({os.path.getsize(args.out)} bytes)")


if __name__ == "__main__":
    main()
