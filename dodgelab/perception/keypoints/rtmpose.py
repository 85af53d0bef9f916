"""``rtmpose``: top-down RTMPose keypoints with onnxruntime (``ecosystem.md`` §5).

Per person box (xyxy, image pixels):

1. centre ``c`` and scale ``s = (w, h) * 1.25``, then grow the short side so that
   ``s_w / s_h = W / H`` (0.75 for the 256x192 models; ``W, H`` come from the session);
2. crop with the rotation-free affine ``M = [[k, 0, W/2 - k c_x], [0, k, H/2 - k c_y]]``,
   ``k = W / s_w`` (equal to mmpose's 3-point ``get_warp_matrix``), ``cv2.warpAffine``
   INTER_LINEAR, zero border;
3. normalise ``(x - [123.675, 116.28, 103.53]) / [58.395, 57.12, 57.375]``, NCHW float32;
4. SimCC decode: ``loc = argmax / r`` per axis with the split ratio ``r = len_x / W``
   (2.0); score ``0.5 (max_x + max_y)`` (rtmlib 0.0.16; the mmpose demo uses the min);
5. back to the image: ``uv = loc / (W, H) * s + c - s / 2`` (= ``M^-1``).

**Colour order.** Frames are RGB; like rtmlib and the mmpose ONNX demo we feed the
network **BGR** pixels with the mean/std above in that (RGB-named) order, so our
keypoints equal rtmlib's on the same image. (The models were trained on RGB; this is
the ecosystem's convention, kept for comparability with logs made with rtmlib.) The
detector also gets BGR, which is what YOLOX/RTMDet were trained on.

**Scores.** Clipped to [0, 1]; a keypoint whose score is <= 0 is invalid: ``uv = -1``,
score 0. A person is reported only with at least ``min_joints`` keypoints scoring
``>= min_score``.

**Boxes.** From the optional detector (:mod:`.detector`), else from each person of the
previous frame (box of its confident keypoints grown by ``box_expansion``, clipped to
the image), else the full frame. Without a detector a newcomer is found only when
every track is lost (the full-frame crop sees one person).

**Identities.** ``track_id`` by greedy IoU matching of the keypoint boxes with the
previous frame's (:class:`IouTracker`); a person missing for one frame gets a new id.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from dodgelab.config import PerceptionConfig
from dodgelab.errors import EncodingError, UsageError
from dodgelab.perception.keypoints.base import KeypointSource, describe_io, open_onnx_session
from dodgelab.perception.keypoints.detector import DetectorKind, PersonDetector, box_iou, nms
from dodgelab.types import COCO17, Keypoints2D, Person2D, RgbdFrame

BBOX_PADDING = 1.25  # rtmlib bbox_xyxy2cs(padding=1.25) / mmpose TopdownAffine
POSE_MEAN = np.array([123.675, 116.28, 103.53], np.float32)
POSE_STD = np.array([58.395, 57.12, 57.375], np.float32)
N_KEYPOINTS = len(COCO17)


# --- the maths of one crop -------------------------------------------------------------

def bbox_xyxy_to_cs(bbox: np.ndarray, padding: float = BBOX_PADDING) -> tuple[np.ndarray,
                                                                                 np.ndarray]:
    """Centre ``(2,)`` and padded scale ``(w, h) * padding`` of an xyxy box."""
    x1, y1, x2, y2 = np.asarray(bbox, np.float64)[:4]
    return np.array([(x1 + x2) / 2, (y1 + y2) / 2]), np.array([x2 - x1, y2 - y1]) * padding


def fix_aspect_ratio(scale: np.ndarray, aspect: float) -> np.ndarray:
    """Grow the short side of ``scale (w, h)`` so that ``w / h == aspect`` (mmpose)."""
    w, h = float(scale[0]), float(scale[1])
    return np.array([w, w / aspect]) if w > h * aspect else np.array([h * aspect, h])


def crop_affine(center: np.ndarray, scale: np.ndarray, input_wh: tuple[int, int]) -> np.ndarray:
    """2x3 image->crop affine ``[[k, 0, W/2 - k c_x], [0, k, H/2 - k c_y]]``, ``k = W / s_w``."""
    W, H = input_wh
    k = W / float(scale[0])
    return np.array([[k, 0.0, W / 2 - k * center[0]], [0.0, k, H / 2 - k * center[1]]])


def simcc_decode(simcc_x: np.ndarray, simcc_y: np.ndarray,
                 split_ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """Crop-pixel locations ``(K, 2)`` and scores ``(K,)`` from SimCC ``(K, Lx)``, ``(K, Ly)``.

    ``loc = argmax / split_ratio``; score ``0.5 (max_x + max_y)`` (rtmlib); locations of
    scores <= 0 are set to -1 (invalid).
    """
    sx = np.asarray(simcc_x).reshape(-1, simcc_x.shape[-1])
    sy = np.asarray(simcc_y).reshape(-1, simcc_y.shape[-1])
    ix, iy = sx.argmax(1), sy.argmax(1)
    rows = np.arange(sx.shape[0])
    score = 0.5 * (sx[rows, ix].astype(np.float64) + sy[rows, iy])
    locs = np.stack([ix, iy], 1) / float(split_ratio)
    locs[score <= 0] = -1.0
    return locs, score


def crop_to_image(locs: np.ndarray, center: np.ndarray, scale: np.ndarray,
                  input_wh: tuple[int, int]) -> np.ndarray:
    """Inverse of :func:`crop_affine`: ``uv = loc / (W, H) * s + c - s / 2``."""
    return locs / np.asarray(input_wh, np.float64) * scale + center - scale / 2


def keypoint_box(uv: np.ndarray, score: np.ndarray, min_score: float) -> np.ndarray | None:
    """xyxy box of the keypoints scoring ``>= min_score``, or None when there are none."""
    ok = score >= min_score
    if not ok.any():
        return None
    p = uv[ok]
    return np.array([p[:, 0].min(), p[:, 1].min(), p[:, 0].max(), p[:, 1].max()])


def expand_box(box: np.ndarray, factor: float, width: int, height: int) -> np.ndarray | None:
    """Grow an xyxy box by ``factor`` about its centre and clip it to the image (None if empty)."""
    c = (box[:2] + box[2:]) / 2
    half = (box[2:] - box[:2]) / 2 * factor
    out = np.concatenate([np.maximum(c - half, 0), np.minimum(c + half, [width, height])])
    return out if (out[2] > out[0] and out[3] > out[1]) else None


# --- the network ---------------------------------------------------------------------

class RtmPoseModel:
    """One RTMPose ONNX session: signature check, :meth:`preprocess`, :meth:`run`,
    :meth:`postprocess`. Input size and SimCC lengths are read from the session."""

    def __init__(self, path: str | Path, *, providers: Sequence[str] | None = None,
                 intra_op_threads: int = 1) -> None:
        self.path = Path(path)
        self.session = open_onnx_session(path, "pose model", providers=providers,
                                         intra_op_threads=intra_op_threads)
        self._check_signature()

    def _check_signature(self) -> None:
        ins, outs = self.session.get_inputs(), self.session.get_outputs()
        expected = ("expected an RTMPose SimCC model: input float32 [1,3,H,W] (e.g. "
                    "input[1,3,256,192]) and outputs simcc_x [1,17,r*W], simcc_y [1,17,r*H]")
        got = f"got inputs {describe_io(ins)} and outputs {describe_io(outs)}"

        def bad(why: str = "") -> UsageError:
            return UsageError(f"pose model {self.path}: {expected}; {got}{why}")

        if len(ins) != 1 or len(ins[0].shape) != 4 or ins[0].type != "tensor(float)":
            raise bad()
        n, c, H, W = ins[0].shape
        if c != 3 or not isinstance(H, int) or not isinstance(W, int) or (
                isinstance(n, int) and n != 1):
            raise bad(" (need 3 channels, a static H, W and batch 1)")
        by_name = {o.name: o for o in outs}
        if "simcc_x" in by_name and "simcc_y" in by_name:
            ox, oy = by_name["simcc_x"], by_name["simcc_y"]
        elif len(outs) == 2:
            ox, oy = outs
        else:
            raise bad()
        if len(ox.shape) != 3 or len(oy.shape) != 3:
            raise bad()
        for o in (ox, oy):
            if isinstance(o.shape[1], int) and o.shape[1] != N_KEYPOINTS:
                raise bad(f" ({o.shape[1]} keypoints: only COCO-17 body models are supported)")
        lx, ly = ox.shape[2], oy.shape[2]
        if isinstance(lx, int) and isinstance(ly, int) and abs(lx / W - ly / H) > 1e-9:
            raise bad(f" (split ratios {lx}/{W} and {ly}/{H} differ)")
        self.input_name: str = ins[0].name
        self.input_wh: tuple[int, int] = (W, H)
        self.aspect = W / H
        self.output_names = [ox.name, oy.name]
        self._inv_std = (1.0 / POSE_STD).astype(np.float32)

    def preprocess(self, rgb: np.ndarray, bbox: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                     np.ndarray]:
        """Network input ``[1, 3, H, W]`` (BGR, normalised), centre and scale of the crop."""
        center, scale = bbox_xyxy_to_cs(bbox)
        scale = fix_aspect_ratio(scale, self.aspect)
        W, H = self.input_wh
        crop = cv2.warpAffine(rgb, crop_affine(center, scale, self.input_wh), (W, H),
                              flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                              borderValue=(0, 0, 0))
        x = np.empty((1, 3, H, W), np.float32)
        planes = cv2.split(crop)
        for ch in range(3):  # tensor channel ch is B, G, R = RGB channel 2 - ch
            x[0, ch] = planes[2 - ch]
            x[0, ch] -= POSE_MEAN[ch]
            x[0, ch] *= self._inv_std[ch]
        return x, center, scale

    def run(self, x: np.ndarray) -> list[np.ndarray]:
        """``session.run`` -> ``[simcc_x, simcc_y]``."""
        return self.session.run(self.output_names, {self.input_name: x})

    def postprocess(self, outputs: Sequence[np.ndarray], center: np.ndarray,
                    scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image-pixel keypoints ``(17, 2)`` (-1 = invalid) and scores ``(17,)`` in [0, 1]."""
        sx, sy = outputs[0], outputs[1]
        W, H = self.input_wh
        rx, ry = sx.shape[-1] / W, sy.shape[-1] / H
        if sx.shape[-2] != N_KEYPOINTS or sy.shape[-2] != N_KEYPOINTS or abs(rx - ry) > 1e-9:
            raise EncodingError(f"pose model {self.path} returned SimCC shapes "
                                f"{list(sx.shape)}, {list(sy.shape)}; expected [1,17,r*{W}], "
                                f"[1,17,r*{H}]")
        locs, score = simcc_decode(sx[0] if sx.ndim == 3 else sx,
                                   sy[0] if sy.ndim == 3 else sy, rx)
        uv = crop_to_image(locs, center, scale, self.input_wh)
        invalid = score <= 0
        uv[invalid] = -1.0
        return uv, np.clip(score, 0.0, 1.0)

    def __call__(self, rgb: np.ndarray, bbox: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Keypoints and scores of the person in ``bbox`` (xyxy pixels) of an RGB image."""
        x, c, s = self.preprocess(rgb, bbox)
        return self.postprocess(self.run(x), c, s)


# --- identities ---------------------------------------------------------------------

class IouTracker:
    """Greedy IoU association with the previous frame's boxes; new ids count up from 0."""

    def __init__(self, iou_min: float = 0.3) -> None:
        self.iou_min = float(iou_min)
        self.reset()

    def reset(self) -> None:
        """Forget the previous frame and restart ids at 0."""
        self._boxes = np.zeros((0, 4))
        self._ids: list[int] = []
        self._next_id = 0

    def assign(self, boxes: np.ndarray) -> list[int]:
        """Track ids for ``boxes (N, 4)``; pairs are taken by decreasing IoU >= ``iou_min``."""
        boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
        ids = [-1] * len(boxes)
        if len(boxes) and len(self._boxes):
            iou = box_iou(boxes, self._boxes)
            order = np.argsort(-iou, axis=None, kind="stable")
            used_new, used_old = set(), set()
            for flat in order:
                i, j = divmod(int(flat), iou.shape[1])
                if iou[i, j] < self.iou_min:
                    break
                if i in used_new or j in used_old:
                    continue
                ids[i] = self._ids[j]
                used_new.add(i)
                used_old.add(j)
        for i, tid in enumerate(ids):
            if tid < 0:
                ids[i] = self._next_id
                self._next_id += 1
        self._boxes, self._ids = boxes, ids
        return ids


# --- the source ---------------------------------------------------------------------

class RtmPoseSource(KeypointSource):
    """RTMPose (+ optional YOLOX/RTMDet detector) keypoints of every person in a frame.

    Parameters:
        pose_model: RTMPose SimCC ``.onnx`` (e.g. mmdeploy's ``end2end.onnx``).
        det_model: optional person detector ``.onnx`` (YOLOX/RTMDet contract); without
            it boxes come from the previous frame's keypoints, else the full frame.
        min_score: keypoint score counted as confident (default
            ``PerceptionConfig.keypoint_min_score``).
        providers: onnxruntime execution providers (default CPU).
        det_kind: ``"yolox"`` (raw 0-255 input) or ``"rtmdet"`` (normalised input).
        config: the :class:`PerceptionConfig` for the remaining thresholds.
        intra_op_threads: onnxruntime intra-op threads; 1 (default) is deterministic and
            independent of the machine, 0 lets onnxruntime use every core.

    ``latency_ms`` of the output is the measured wall time of the call (detector,
    crops, networks and decoding), so it varies from run to run; ``last_timings_ms``
    splits it into ``detect``, ``pose_net`` and ``prepost``, and ``last_box_origin``
    says where the boxes came from.
    """

    name = "rtmpose"

    def __init__(self, pose_model: str | Path, det_model: str | Path | None = None,
                 min_score: float | None = None,
                 providers: Sequence[str] | None = ("CPUExecutionProvider",), *,
                 det_kind: DetectorKind = "yolox", config: PerceptionConfig | None = None,
                 intra_op_threads: int = 1) -> None:
        cfg = config or PerceptionConfig()
        self.min_score = float(cfg.keypoint_min_score if min_score is None else min_score)
        self.min_joints = max(1, int(cfg.keypoint_min_joints))
        self.box_expansion = float(cfg.keypoint_box_expansion)
        self.dedup_iou = float(cfg.person_dedup_iou)
        self.pose = RtmPoseModel(pose_model, providers=providers,
                                 intra_op_threads=intra_op_threads)
        self.detector = None if det_model is None else PersonDetector(
            det_model, kind=det_kind, score_thr=cfg.det_score_thr, nms_iou=cfg.det_nms_iou,
            providers=providers, intra_op_threads=intra_op_threads)
        self.tracker = IouTracker(cfg.track_iou_min)
        self._prev: list[Person2D] = []
        self.last_timings_ms: dict[str, float] = {}
        self.last_box_origin = ""  # detector | previous | full_frame (after a fallback)

    def reset(self) -> None:
        """Forget previous keypoints and tracks (call between recordings)."""
        self.tracker.reset()
        self._prev = []
        self.last_timings_ms = {}
        self.last_box_origin = ""

    def person_boxes(self, rgb: np.ndarray) -> tuple[np.ndarray, str]:
        """Boxes ``(N, 4)`` to crop this frame and where they came from
        (``detector``, ``previous``, ``full_frame``)."""
        h, w = rgb.shape[:2]
        if self.detector is not None:
            return self.detector(rgb)[0], "detector"
        boxes = []
        for p in self._prev:
            b = keypoint_box(p.uv, p.score, self.min_score)
            b = None if b is None else expand_box(b, self.box_expansion, w, h)
            if b is not None:
                boxes.append(b)
        if boxes:
            return np.array(boxes), "previous"
        return self.full_frame_box(rgb), "full_frame"

    @staticmethod
    def full_frame_box(rgb: np.ndarray) -> np.ndarray:
        """The whole image as one box ``[[0, 0, W, H]]`` (rtmlib's no-box behaviour)."""
        return np.array([[0.0, 0.0, rgb.shape[1], rgb.shape[0]]])

    def _estimate(self, rgb: np.ndarray, boxes: np.ndarray,
                  t: dict[str, float]) -> list[tuple[np.ndarray, np.ndarray]]:
        found = []
        for box in boxes:
            t0 = time.perf_counter()
            x, c, s = self.pose.preprocess(rgb, box)
            t1 = time.perf_counter()
            out = self.pose.run(x)
            t2 = time.perf_counter()
            uv, score = self.pose.postprocess(out, c, s)
            t["pose_net"] += (t2 - t1) * 1e3
            t["prepost"] += (t1 - t0 + time.perf_counter() - t2) * 1e3
            if int((score >= self.min_score).sum()) >= self.min_joints:
                found.append((uv, score))
        return found

    def __call__(self, frame: RgbdFrame) -> Keypoints2D | None:
        """Keypoints of every person in ``frame.rgb``, or None (no image / nobody found)."""
        rgb = frame.rgb
        if rgb is None:
            return None
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise EncodingError(f"rtmpose needs an RGB uint8 (H, W, 3) image, got "
                                f"{rgb.dtype} {tuple(rgb.shape)} at stamp {frame.stamp_ns}")
        t_start = time.perf_counter()
        t = {"detect": 0.0, "pose_net": 0.0, "prepost": 0.0}
        boxes, origin = self.person_boxes(rgb)
        t["detect"] = (time.perf_counter() - t_start) * 1e3
        found = self._estimate(rgb, boxes, t)
        if not found and origin == "previous":  # every track lost: look at the whole frame
            origin = "full_frame"
            found = self._estimate(rgb, self.full_frame_box(rgb), t)
        t0 = time.perf_counter()
        persons = self._identify(found)
        t["prepost"] += (time.perf_counter() - t0) * 1e3
        self._prev = persons
        self.last_timings_ms = t
        self.last_box_origin = origin
        if not persons:
            return None
        return Keypoints2D(stamp_ns=frame.stamp_ns, persons=persons,
                           latency_ms=(time.perf_counter() - t_start) * 1e3)

    def _identify(self, found: list[tuple[np.ndarray, np.ndarray]]) -> list[Person2D]:
        """Drop duplicate people (keypoint boxes overlapping > dedup IoU), assign track ids."""
        if not found:
            self.tracker.assign(np.zeros((0, 4)))
            return []
        boxes = np.array([keypoint_box(uv, s, self.min_score) for uv, s in found])
        quality = np.array([s[s >= self.min_score].mean() for _, s in found])
        keep = np.sort(nms(boxes, quality, self.dedup_iou))
        ids = self.tracker.assign(boxes[keep])
        return [Person2D(track_id=tid, uv=found[i][0], score=found[i][1])
                for tid, i in zip(ids, keep, strict=True)]
