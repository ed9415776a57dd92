"""The `strands` method, step 1 on its own: P(wire) of every pixel from a small convolutional network.

Otsu's threshold on the colour difference to the background (`strands.mask`) can only pass what
differs from a plain floor: on a print, a photograph or splatter it passes whole regions of
background and loses the wires whose colour is close to the floor's. A wire is a band of nearly
constant width bounded by two parallel edges and shaded as a cylinder; a few convolutions learn
that from the synthetic scenes (`tools/train_wire_net.py`: the data, the seed, the loss).

The network was trained at a fixed size, the image's shorter side at `WORKING_PX` (smaller images
at their own size); P(wire) is the larger of its outputs at that size and at `SCALES` times it
(1.5: thin wires, two or three working pixels wide, resolve there; wide tubes at the training
size; measured in docs/evaluation.md, issue 16 round 5; networks trained at 360 and 480 px
were no better, round 12). The network, in two parts (`GRAPH`):

- a 3x3 convolution at the working size (16 channels: edges, colours) and a strided one to half
  of it (32 channels), then four 3x3 convolutions there dilated 2, 4, 8 and 16: the context module
  of Yu and Koltun ("Multi-scale context aggregation by dilated convolutions", ICLR 2016), a
  receptive field of 125 working pixels, wide enough to see both edges of a wire, the floor on
  either side, the shading across it and the wire going on beyond the one crossing it (issue 16
  round 10: the fourth, dilated 16, added; 61 working pixels before);
- back up by nearest-neighbour doubling, added to the first features (1x1 convolutions, as the
  skip connections of a U-Net: Ronneberger et al., MICCAI 2015), a 1x1 convolution to the logit,
  then bilinear to the image's size.

Run by OpenCV's DNN module from `wire_net.onnx` (42 k weights, 168 KB) beside this file; loaded once
per `Workspace` and thread (OpenCV fits a read network to each input size). Where it is used:
`strands.mask.strand_mask`.
"""

from __future__ import annotations

import os

import cv2
import numpy as np

from detector.workspace import DEFAULT

WORKING_PX = 240  # the training size (tools/train_wire_net.py)
SCALES = (1.0, 1.5)  # where it runs, times WORKING_PX: P(wire) is the larger
PATH = os.path.join(os.path.dirname(__file__), "wire_net.onnx")
# The network, op by op: ("conv", name, input, in channels, out channels, kernel, stride, dilation,
# ReLU?), ("up", name, input): nearest, twice the size, ("add", name, a, b, ReLU?). The last op's
# output goes through a sigmoid. Read by `onnx_model` and by tools/train_wire_net.py.
GRAPH = (
    ("conv", "c1", "input", 3, 16, 3, 1, 1, True),  # working size W
    ("conv", "c2", "c1", 16, 32, 3, 2, 1, True),  # W / 2: the context
    ("conv", "c3", "c2", 32, 32, 3, 1, 2, True),
    ("conv", "c4", "c3", 32, 32, 3, 1, 4, True),
    ("conv", "c5", "c4", 32, 32, 3, 1, 8, True),
    ("conv", "c6", "c5", 32, 32, 3, 1, 16, True),
    ("conv", "p5", "c6", 32, 8, 1, 1, 1, False),
    ("up", "u5", "p5"),  # W
    ("conv", "p1", "c1", 16, 8, 1, 1, 1, False),
    ("add", "a1", "u5", "p1", True),
    ("conv", "out", "a1", 8, 1, 1, 1, 1, False),
)
CONVS = tuple(op for op in GRAPH if op[0] == "conv")
MULTIPLE = 2 ** sum(op[0] == "up" for op in GRAPH)  # the working size's sides: each "up" doubles exactly


def working_scale(shape, scale: float = 1.0) -> float:
    """The factor from an image of `shape` (h, w) to the network's working size (times `scale`)."""
    return min(1.0, scale * WORKING_PX / min(shape[:2]))


def working_pixel(shape) -> int:
    """One pixel of the network's working size, in whole pixels of an image of `shape` (at least 1)."""
    return max(1, round(1 / working_scale(shape)))


def working_size(shape, scale: float = 1.0) -> tuple[int, int]:
    """(w, h) of the working image: multiples of `MULTIPLE`, so that the context maps back exactly."""
    s, m = working_scale(shape, scale), MULTIPLE
    h, w = shape[:2]
    return max(m, m * round(w * s / m)), max(m, m * round(h * s / m))


def wire_probability(image: np.ndarray, ws=DEFAULT) -> np.ndarray:
    """float32 HxW P(wire) of a BGR uint8 image, at its full size: the larger of the network's
    outputs at the working sizes of `SCALES` (each bilinear to the full size)."""
    h, w = image.shape[:2]
    net = ws.model(PATH, cv2.dnn.readNetFromONNX)
    out = None
    for size in dict.fromkeys(working_size(image.shape, s) for s in SCALES):  # the same size once
        small = cv2.resize(image, size, interpolation=cv2.INTER_AREA) if size != (w, h) else image
        net.setInput(cv2.dnn.blobFromImage(small, 1.0 / 255.0, mean=(127.5, 127.5, 127.5)))  # x / 255 - 0.5
        p = net.forward()[0, 0]
        p = cv2.resize(p, (w, h), interpolation=cv2.INTER_LINEAR) if size != (w, h) else p
        out = p if out is None else np.maximum(out, p, out=out)
    return out


def onnx_model(weights: dict):
    """The ONNX model of GRAPH with `weights` {conv name: (W, b)}, for `tools/train_wire_net.py`
    (needs the `onnx` package: the `train` extra)."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    inits = [numpy_helper.from_array(np.array([1, 1, 2, 2], np.float32), "scales")]
    nodes = []
    for op in GRAPH:
        kind, name = op[:2]
        relu = False
        if kind == "conv":
            _, _, src, _, _, k, stride, dil, relu = op
            wt, b = weights[name]
            inits += [numpy_helper.from_array(wt.astype(np.float32), f"{name}.w")]
            inits += [numpy_helper.from_array(b.astype(np.float32), f"{name}.b")]
            attrs = dict(kernel_shape=[k, k], strides=[stride] * 2, pads=[dil * (k // 2)] * 4, dilations=[dil] * 2)
            nodes.append(helper.make_node("Conv", [src, f"{name}.w", f"{name}.b"], [name + "~" * relu], **attrs))
        elif kind == "up":
            attrs = dict(mode="nearest", coordinate_transformation_mode="asymmetric", nearest_mode="floor")
            nodes.append(helper.make_node("Resize", [op[2], "", "scales"], [name], **attrs))
        else:
            _, _, a, b, relu = op
            nodes.append(helper.make_node("Add", [a, b], [name + "~" * relu]))
        if relu:
            nodes.append(helper.make_node("Relu", [name + "~"], [name]))
    nodes.append(helper.make_node("Sigmoid", [GRAPH[-1][1]], ["probability"]))
    graph = helper.make_graph(
        nodes,
        "wire_net",
        [helper.make_tensor_value_info("input", TensorProto.FLOAT, [1, 3, "h", "w"])],
        [helper.make_tensor_value_info("probability", TensorProto.FLOAT, [1, 1, "h", "w"])],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    return model
