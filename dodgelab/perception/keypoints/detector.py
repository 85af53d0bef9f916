"""Person boxes from a YOLOX (or RTMDet) ONNX detector, plus the box maths they share.

Contract (``ecosystem.md`` §5, rtmlib's ``YOLOX``):

* **Input**: one float32 ``[1, 3, H, W]`` tensor. The image is letterboxed into an
  ``H x W`` canvas filled with 114, placed top-left after scaling by
  ``ratio = min(H/h, W/w)`` (``cv2.resize``, INTER_LINEAR). Pixels are **BGR** (both
  YOLOX and RTMDet are trained on BGR); ``kind="yolox"`` feeds raw 0-255 values,
  ``kind="rtmdet"`` normalises with mean (103.53, 116.28, 123.675) and std
  (57.375, 57.12, 58.395) in B, G, R order.
* **Output, NMS included** (mmdeploy export): ``dets`` ``[1, N, 5]`` = x1, y1, x2, y2,
  score in canvas pixels and ``labels`` ``[1, N]``. Boxes are divided by ``ratio``;
  those with score > ``score_thr`` and label 0 (COCO "person") are kept.
* **Output, raw YOLOX grid** (export without NMS): one ``[1, A, 5 + C]`` tensor with
  ``A = sum(H/s * W/s)`` over strides 8, 16, 32; rows are (dx, dy, log w, log h,
  objectness, class scores). Decoded as ``xy = (d + grid) * s``, ``wh = exp(.) * s``,
  score = objectness * person score, then greedy NMS at ``nms_iou``. RTMDet raw heads
  are not supported (export RTMDet with NMS).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from dodgelab.errors import UsageError
from dodgelab.perception.keypoints.base import describe_io, open_onnx_session

DetectorKind = Literal["yolox", "rtmdet"]
LETTERBOX_FILL = 114
YOLOX_STRIDES = (8, 16, 32)
RTMDET_MEAN_BGR = np.array([103.53, 116.28, 123.675], np.float32)
RTMDET_STD_BGR = np.array([57.375, 57.12, 58.395], np.float32)
PERSON_LABEL = 0  # COCO class 0


def box_area(b: np.ndarray) -> np.ndarray:
    """Areas of ``(N, 4)`` xyxy boxes (0 for degenerate ones)."""
    return np.clip(b[:, 2] - b[:, 0], 0, None) * np.clip(b[:, 3] - b[:, 1], 0, None)


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Intersection over union ``(N, M)`` of xyxy boxes ``a (N, 4)`` and ``b (M, 4)``."""
    a = np.asarray(a, np.float64).reshape(-1, 4)
    b = np.asarray(b, np.float64).reshape(-1, 4)
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    wh = np.clip(rb - lt, 0, None)
    inter = wh[..., 0] * wh[..., 1]
    union = box_area(a)[:, None] + box_area(b)[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def nms(boxes: np.ndarray, scores: np.ndarray, iou_thr: float) -> np.ndarray:
    """Greedy non-maximum suppression; indices kept, best score first (ties: lower index)."""
    order = np.argsort(-np.asarray(scores), kind="stable")
    keep: list[int] = []
    while order.size:
        i = int(order[0])
        keep.append(i)
        if order.size == 1:
            break
        iou = box_iou(boxes[i : i + 1], boxes[order[1:]])[0]
        order = order[1:][iou <= iou_thr]
    return np.array(keep, dtype=np.int64)


def yolox_grid_decode(raw: np.ndarray, input_hw: tuple[int, int],
                      strides: Sequence[int] = YOLOX_STRIDES) -> tuple[np.ndarray, np.ndarray]:
    """Raw YOLOX rows ``(A, 5 + C)`` -> canvas xyxy boxes ``(A, 4)``, scores ``(A, C)``."""
    H, W = input_hw
    grids, exp_strides = [], []
    for s in strides:
        gy, gx = np.mgrid[0 : H // s, 0 : W // s]
        grids.append(np.stack([gx.ravel(), gy.ravel()], 1))
        exp_strides.append(np.full((gx.size, 1), s, np.float64))
    grid = np.concatenate(grids)
    stride = np.concatenate(exp_strides)
    if raw.shape[0] != grid.shape[0]:
        raise UsageError(f"raw YOLOX output has {raw.shape[0]} rows but a {W}x{H} input with "
                         f"strides {tuple(strides)} gives {grid.shape[0]}")
    raw = raw.astype(np.float64)
    cxy = (raw[:, :2] + grid) * stride
    wh = np.exp(raw[:, 2:4]) * stride
    boxes = np.concatenate([cxy - wh / 2, cxy + wh / 2], 1)
    scores = raw[:, 4:5] * raw[:, 5:]
    return boxes, scores


class PersonDetector:
    """An ONNX person detector with the YOLOX/RTMDet contract (see the module docstring).

    Parameters: ``model`` the .onnx file; ``kind`` the input normalisation
    (``"yolox"`` raw 0-255 BGR, ``"rtmdet"`` mean/std normalised BGR); ``score_thr`` the
    minimum person score; ``nms_iou`` the IoU for NMS of raw grid outputs;
    ``providers``/``intra_op_threads`` as :func:`open_onnx_session`.
    """

    def __init__(self, model: str | Path, *, kind: DetectorKind = "yolox",
                 score_thr: float = 0.3, nms_iou: float = 0.45,
                 providers: Sequence[str] | None = None, intra_op_threads: int = 1) -> None:
        if kind not in ("yolox", "rtmdet"):
            raise UsageError(f"detector kind must be 'yolox' or 'rtmdet', not {kind!r}")
        self.kind: DetectorKind = kind
        self.score_thr = float(score_thr)
        self.nms_iou = float(nms_iou)
        self.path = Path(model)
        self.session = open_onnx_session(model, "detector model", providers=providers,
                                         intra_op_threads=intra_op_threads)
        self._check_signature()

    def _check_signature(self) -> None:
        sess = self.session
        ins, outs = sess.get_inputs(), sess.get_outputs()
        expected = ("expected a YOLOX/RTMDet detector: input float32 [1,3,H,W] and outputs "
                    "dets [1,N,5] + labels [1,N] (NMS included) or one raw [1,A,5+C] grid")
        got = f"got inputs {describe_io(ins)} and outputs {describe_io(outs)}"
        bad = UsageError(f"detector model {self.path}: {expected}; {got}")
        if len(ins) != 1 or len(ins[0].shape) != 4 or ins[0].type != "tensor(float)":
            raise bad
        n, c, H, W = ins[0].shape
        if c != 3 or not isinstance(H, int) or not isinstance(W, int) or (
                isinstance(n, int) and n != 1):
            raise bad
        self.input_name: str = ins[0].name
        self.input_hw: tuple[int, int] = (H, W)
        by_name = {o.name: o for o in outs}
        dets = by_name.get("dets") or next(
            (o for o in outs if len(o.shape) == 3 and o.shape[-1] == 5), None)
        labels = by_name.get("labels") or next(
            (o for o in outs if o is not dets and len(o.shape) == 2), None)
        if dets is not None and len(dets.shape) == 3 and dets.shape[-1] == 5:
            if labels is not None and len(labels.shape) != 2:
                raise bad
            self.mode = "nms"
            self.output_names = [dets.name] + ([labels.name] if labels is not None else [])
        elif len(outs) == 1 and len(outs[0].shape) == 3 and (
                not isinstance(outs[0].shape[-1], int) or outs[0].shape[-1] >= 6):
            a = outs[0].shape[1]
            n_rows = sum((H // s) * (W // s) for s in YOLOX_STRIDES)
            if isinstance(a, int) and a != n_rows:
                raise UsageError(f"detector model {self.path}: raw YOLOX output has {a} rows, "
                                 f"expected {n_rows} for a {W}x{H} input (strides 8/16/32)")
            self.mode = "raw"
            self.output_names = [outs[0].name]
        else:
            raise bad

    def preprocess(self, rgb: np.ndarray) -> tuple[np.ndarray, float]:
        """Letterboxed BGR ``[1, 3, H, W]`` float32 tensor and the letterbox ratio.

        The image is scaled by ``ratio = min(H/h, W/w)`` (INTER_LINEAR) into the top-left
        of a canvas of 114.
        """
        H, W = self.input_hw
        h, w = rgb.shape[:2]
        ratio = min(H / h, W / w)
        nw, nh = int(w * ratio), int(h * ratio)
        img = rgb if (nw, nh) == (w, h) else cv2.resize(rgb, (nw, nh),
                                                         interpolation=cv2.INTER_LINEAR)
        x = np.empty((1, 3, H, W), np.float32)
        x[0, :, nh:, :] = LETTERBOX_FILL
        x[0, :, :nh, nw:] = LETTERBOX_FILL
        planes = cv2.split(img)
        for c in range(3):  # tensor channel c is B, G, R: source RGB channel 2 - c
            x[0, c, :nh, :nw] = planes[2 - c]
        if self.kind == "rtmdet":
            x -= RTMDET_MEAN_BGR[None, :, None, None]
            x /= RTMDET_STD_BGR[None, :, None, None]
        return x, ratio

    def postprocess(self, outputs: Sequence[np.ndarray], ratio: float) -> tuple[np.ndarray,
                                                                                np.ndarray]:
        """Person boxes ``(N, 4)`` xyxy in image pixels and scores ``(N,)``, best first."""
        if self.mode == "nms":
            dets = np.asarray(outputs[0]).reshape(-1, 5).astype(np.float64)
            boxes, scores = dets[:, :4] / ratio, dets[:, 4]
            keep = scores > self.score_thr
            if len(outputs) > 1:
                keep &= np.asarray(outputs[1]).reshape(-1) == PERSON_LABEL
            boxes, scores = boxes[keep], scores[keep]
            order = np.argsort(-scores, kind="stable")
            return boxes[order], scores[order]
        raw = np.asarray(outputs[0])[0]
        boxes, cls_scores = yolox_grid_decode(raw, self.input_hw)
        scores = cls_scores[:, PERSON_LABEL]
        keep = scores > self.score_thr
        boxes, scores = boxes[keep] / ratio, scores[keep]
        k = nms(boxes, scores, self.nms_iou)
        return boxes[k], scores[k]

    def __call__(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Person boxes (image pixels, xyxy) and scores for an RGB uint8 image."""
        x, ratio = self.preprocess(rgb)
        outputs = self.session.run(self.output_names, {self.input_name: x})
        return self.postprocess(outputs, ratio)
