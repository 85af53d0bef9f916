"""Tiny ONNX models with the RTMPose / YOLOX signatures, for tests and benchmarks only.

Nothing here is a real network and nothing is downloaded: the graphs are built with
``onnx.helper`` (opset 17) so the pre- and post-processing around the network can be
exercised through onnxruntime. ``onnx`` is a test extra (``pip install .[test]``) and is
imported lazily, so importing this module costs nothing at run time.

* :func:`constant_model` — the outputs are given arrays. Float outputs depend
  (with weight 0) on the input through ``GlobalAveragePool -> Flatten -> MatMul(zeros)
  -> Reshape -> Add(constant)`` so the input is really consumed; integer outputs are
  constants. With SimCC arrays whose peaks encode known keypoints this is the
  "known peaks" RTMPose model of ``ecosystem.md`` §5; with ``dets``/``labels`` it is
  a YOLOX detector with NMS included.
* :func:`dot_pose_model` — an RTMPose-signature model that puts every keypoint's SimCC
  peak at the brightest pixel of input channel 0, so the forward crop, the channel
  order and the inverse mapping are tested together.
* :func:`gated_pose_model` — fixed peaks that vanish when the crop holds nothing bright
  (a person "lost"), for the full-frame fallback.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

OPSET = 17

#: The exact RTMPose-m body7 256x192 signature (ecosystem.md §5).
RTMPOSE_INPUT = ("input", (1, 3, 256, 192))
RTMPOSE_OUTPUTS = (("simcc_x", (1, 17, 384)), ("simcc_y", (1, 17, 512)))


def _onnx() -> Any:
    try:
        import onnx
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("building test ONNX models needs the 'onnx' package "
                          "(pip install 'dodgelab[test]')") from e
    return onnx


Dim = int | str


def _elem_type(dtype: np.dtype) -> int:
    onnx = _onnx()
    return int(onnx.helper.np_dtype_to_tensor_dtype(np.dtype(dtype)))


def constant_model(path: str | Path, outputs: Mapping[str, np.ndarray], *,
                   input_name: str = RTMPOSE_INPUT[0],
                   input_shape: Sequence[int] = RTMPOSE_INPUT[1],
                   output_shapes: Mapping[str, Sequence[Dim]] | None = None) -> Path:
    """Write an ONNX model whose outputs are the given arrays, whatever the input.

    ``input_shape`` must be static ``[1, C, H, W]``. ``output_shapes`` may declare
    symbolic dims (e.g. ``{"dets": [1, "N", 5]}``) as exported detectors do; by
    default each output is declared with its array's shape. Returns ``path``.
    """
    onnx = _onnx()
    h = onnx.helper
    nh = onnx.numpy_helper
    path = Path(path)
    n, c = int(input_shape[0]), int(input_shape[1])
    nodes: list[Any] = []
    inits: list[Any] = []
    outs: list[Any] = []
    any_float = any(np.asarray(a).dtype.kind == "f" for a in outputs.values())
    if any_float:
        nodes += [h.make_node("GlobalAveragePool", [input_name], ["gap"]),
                  h.make_node("Flatten", ["gap"], ["feat"], axis=1)]
    for name, arr in outputs.items():
        arr = np.asarray(arr)
        declared = list((output_shapes or {}).get(name, arr.shape))
        if arr.dtype.kind == "f":
            arr = arr.astype(np.float32)
            inits += [nh.from_array(np.zeros((c, arr.size), np.float32), f"{name}_w"),
                      nh.from_array(np.array((n, *arr.shape[1:]), np.int64), f"{name}_shape"),
                      nh.from_array(arr, f"{name}_const")]
            nodes += [h.make_node("MatMul", ["feat", f"{name}_w"], [f"{name}_mm"]),
                      h.make_node("Reshape", [f"{name}_mm", f"{name}_shape"], [f"{name}_r"]),
                      h.make_node("Add", [f"{name}_r", f"{name}_const"], [name])]
        else:
            nodes.append(h.make_node("Constant", [], [name], value=nh.from_array(arr, name)))
        outs.append(h.make_tensor_value_info(name, _elem_type(arr.dtype), declared))
    graph = h.make_graph(
        nodes, "dodgelab_constant_model",
        [h.make_tensor_value_info(input_name, onnx.TensorProto.FLOAT, list(input_shape))],
        outs, initializer=inits)
    model = h.make_model(graph, opset_imports=[h.make_opsetid("", OPSET)],
                         producer_name="dodgelab-testmodels")
    model.ir_version = min(model.ir_version, 8)
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def simcc_peaks(bins_x: np.ndarray, bins_y: np.ndarray, len_x: int, len_y: int,
                vals_x: np.ndarray | float = 0.9, vals_y: np.ndarray | float = 0.8,
                floor: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """SimCC arrays ``[1, K, len]`` that are ``floor`` everywhere except ``vals`` at ``bins``."""
    bins_x = np.asarray(bins_x, int)
    bins_y = np.asarray(bins_y, int)
    k = bins_x.shape[0]
    sx = np.full((1, k, len_x), floor, np.float32)
    sy = np.full((1, k, len_y), floor, np.float32)
    sx[0, np.arange(k), bins_x] = vals_x
    sy[0, np.arange(k), bins_y] = vals_y
    return sx, sy


def rtmpose_constant_model(path: str | Path, bins_x: np.ndarray, bins_y: np.ndarray, *,
                           input_hw: tuple[int, int] = (256, 192), split_ratio: float = 2.0,
                           vals_x: np.ndarray | float = 0.9,
                           vals_y: np.ndarray | float = 0.8) -> Path:
    """RTMPose-signature model (``input`` -> ``simcc_x``, ``simcc_y``) with fixed peaks."""
    H, W = input_hw
    sx, sy = simcc_peaks(bins_x, bins_y, int(W * split_ratio), int(H * split_ratio),
                         vals_x, vals_y)
    return constant_model(path, {"simcc_x": sx, "simcc_y": sy}, input_shape=(1, 3, H, W))


def dot_pose_model(path: str | Path, *, input_hw: tuple[int, int] = (256, 192),
                   split_ratio: int = 2, n_keypoints: int = 17, value: float = 0.9) -> Path:
    """RTMPose-signature model whose K SimCC peaks sit at the brightest pixel of channel 0.

    ``argmax`` over the flattened channel-0 plane gives pixel ``(x, y)`` of the crop; the
    outputs are one-hot at bins ``split_ratio*x`` and ``split_ratio*y`` (times ``value``).
    """
    onnx = _onnx()
    h = onnx.helper
    nh = onnx.numpy_helper
    H, W = input_hw
    Lx, Ly = W * split_ratio, H * split_ratio
    i64 = lambda *v: np.array(v, np.int64)  # noqa: E731
    inits = [
        nh.from_array(i64(0), "s0"), nh.from_array(i64(1), "s1"), nh.from_array(i64(1), "ax1"),
        nh.from_array(i64(1, H * W), "flat"), nh.from_array(i64(W), "w"),
        nh.from_array(i64(split_ratio), "sr"),
        nh.from_array(i64(Lx), "lx"), nh.from_array(i64(Ly), "ly"),
        nh.from_array(np.array([0.0, value], np.float32), "onoff"),
        nh.from_array(i64(1, n_keypoints, 1), "rep"),
    ]
    nodes = [
        h.make_node("Slice", ["input", "s0", "s1", "ax1"], ["c0"]),
        h.make_node("Reshape", ["c0", "flat"], ["c0f"]),
        h.make_node("ArgMax", ["c0f"], ["idx"], axis=1, keepdims=0),  # [1]
        h.make_node("Mod", ["idx", "w"], ["px"]),
        h.make_node("Div", ["idx", "w"], ["py"]),
        h.make_node("Mul", ["px", "sr"], ["bx"]),
        h.make_node("Mul", ["py", "sr"], ["by"]),
        h.make_node("OneHot", ["bx", "lx", "onoff"], ["ohx"], axis=-1),  # [1, Lx]
        h.make_node("OneHot", ["by", "ly", "onoff"], ["ohy"], axis=-1),
        h.make_node("Unsqueeze", ["ohx", "ax1"], ["ux"]),  # [1, 1, Lx]
        h.make_node("Unsqueeze", ["ohy", "ax1"], ["uy"]),
        h.make_node("Tile", ["ux", "rep"], ["simcc_x"]),
        h.make_node("Tile", ["uy", "rep"], ["simcc_y"]),
    ]
    f = onnx.TensorProto.FLOAT
    graph = h.make_graph(
        nodes, "dodgelab_dot_pose", [h.make_tensor_value_info("input", f, [1, 3, H, W])],
        [h.make_tensor_value_info("simcc_x", f, [1, n_keypoints, Lx]),
         h.make_tensor_value_info("simcc_y", f, [1, n_keypoints, Ly])],
        initializer=inits)
    model = h.make_model(graph, opset_imports=[h.make_opsetid("", OPSET)],
                         producer_name="dodgelab-testmodels")
    model.ir_version = min(model.ir_version, 8)
    onnx.checker.check_model(model)
    path = Path(path)
    onnx.save(model, str(path))
    return path


def gated_pose_model(path: str | Path, bins_x: np.ndarray, bins_y: np.ndarray, *,
                     input_hw: tuple[int, int] = (256, 192), split_ratio: int = 2) -> Path:
    """RTMPose-signature model with fixed peaks whose height is ``max(channel 0) / 2.25``.

    A crop containing a bright (255) channel-0 pixel scores about 1; an all-black crop
    (normalised -2.12) gives negative peaks, so every keypoint decodes as invalid: the
    person is "lost". Used to test the full-frame fallback.
    """
    onnx = _onnx()
    h = onnx.helper
    nh = onnx.numpy_helper
    H, W = input_hw
    bins_x = np.asarray(bins_x, int)
    bins_y = np.asarray(bins_y, int)
    k = bins_x.shape[0]
    px = np.zeros((1, k, W * split_ratio), np.float32)
    py = np.zeros((1, k, H * split_ratio), np.float32)
    px[0, np.arange(k), bins_x] = 1.0
    py[0, np.arange(k), bins_y] = 1.0
    i64 = lambda *v: np.array(v, np.int64)  # noqa: E731
    inits = [nh.from_array(i64(0), "s0"), nh.from_array(i64(1), "s1"),
             nh.from_array(i64(1), "ax1"), nh.from_array(np.float32(1 / 2.25), "norm"),
             nh.from_array(px, "px"), nh.from_array(py, "py")]
    nodes = [
        h.make_node("Slice", ["input", "s0", "s1", "ax1"], ["c0"]),
        h.make_node("ReduceMax", ["c0"], ["m"], keepdims=0),  # scalar
        h.make_node("Mul", ["m", "norm"], ["g"]),
        h.make_node("Mul", ["px", "g"], ["simcc_x"]),
        h.make_node("Mul", ["py", "g"], ["simcc_y"]),
    ]
    f = onnx.TensorProto.FLOAT
    graph = h.make_graph(
        nodes, "dodgelab_gated_pose", [h.make_tensor_value_info("input", f, [1, 3, H, W])],
        [h.make_tensor_value_info("simcc_x", f, list(px.shape)),
         h.make_tensor_value_info("simcc_y", f, list(py.shape))], initializer=inits)
    model = h.make_model(graph, opset_imports=[h.make_opsetid("", OPSET)],
                         producer_name="dodgelab-testmodels")
    model.ir_version = min(model.ir_version, 8)
    onnx.checker.check_model(model)
    path = Path(path)
    onnx.save(model, str(path))
    return path


def yolox_nms_model(path: str | Path, boxes_xyxy: np.ndarray, scores: np.ndarray,
                    labels: np.ndarray | None = None, *,
                    input_hw: tuple[int, int] = (640, 640)) -> Path:
    """YOLOX-with-NMS signature (mmdeploy): ``input`` -> ``dets`` [1,N,5], ``labels`` [1,N].

    ``boxes_xyxy`` are in the letterboxed canvas' pixels, as the real export returns them.
    """
    boxes_xyxy = np.asarray(boxes_xyxy, np.float32).reshape(-1, 4)
    n = boxes_xyxy.shape[0]
    dets = np.concatenate([boxes_xyxy, np.asarray(scores, np.float32).reshape(n, 1)], 1)[None]
    lab = np.zeros((1, n), np.int64) if labels is None else np.asarray(labels, np.int64)[None]
    return constant_model(path, {"dets": dets, "labels": lab}, input_shape=(1, 3, *input_hw),
                          output_shapes={"dets": [1, "num_dets", 5], "labels": [1, "num_dets"]})
