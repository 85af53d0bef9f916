"""Ball perception of the Lu et al. 2022 baseline: detect, lift to 3D, 3D-SORT, predict.

Reimplemented from the published description; detector replaced by a
colour-and-shape detector (:mod:`dodgelab.perception.ball_detector`; an ONNX
detector may be supplied). Facts: ``shared/reference/baseline-and-peers.md``;
details follow the public code (arclab-hku/fast-dodging, ``sort_ros``):

- **Depth** of a box: the minimum valid depth in its central 50 %
  (:func:`~dodgelab.perception.ball_detector.box_depth`).
- **3D**: the box centre and that depth through the pinhole (no distortion, no
  ball-radius offset, as published), then to the world with ``frame.T_world_cam``
  whose translation is back-extrapolated by ``-v dt`` (``v`` the camera/UAV velocity
  the caller passes, ``dt = BaselineConfig.pose_dt_s``: how much newer the pose is
  than the detection stamp). dodgelab's reader interpolates the pose *at* the image
  stamp, so the default is 0; the published node paired each box with the newest
  mocap pose and used the detector latency (it also back-rotated by the body rates,
  which are not available here and are not modelled).
- **3D-SORT**: per track a constant-acceleration Kalman filter over the published
  13-state layout ``[p (3), area, aspect, v (3), v_area, v_aspect, a (3)]`` with
  fixed ``dt = 1/30 s``, ``Q = 10 I``, ``R = 1 I``, ``P0 = 5000 I``, H = [I5 0];
  positions in millimetres as in the public code (the gains do not depend on the
  unit, the covariance does: 1 mm^2 of R is the published tuning). Association by
  the Hungarian method (``scipy.optimize.linear_sum_assignment``) on
  ``0.9 (1 - IoU) + 0.2 d_B`` between each track's predicted box (its KF-predicted
  position projected with the current pose, size from area and aspect) and each
  detection, ``d_B`` the Bhattacharyya distance of H-S histograms (50 x 60 bins) of
  the two boxes *in the current image*; tracks unmatched for more than ``maxAge = 2``
  tracker calls die; a track is reported when updated this call with a hit streak
  ``>= minHits = 3``.

  Where this differs from the public code (each a config switch; ``assoc =
  "published"``, ``kf_p0_v_mps = kf_p0_a_mps2 = 0``, ``birth_hit = false``,
  ``depthless_update = false``, ``depthless_birth = false``, ``min_measured = 1``,
  ``track_empty_frames = false`` restore it), and why: a ball at 10 m/s and 4 m moves
  ~32 px a frame, more than its own 7 px box, so

  1. *association* (``assoc = "gated"``): the pair is kept when it lies inside a 3D
     gate, squared Mahalanobis distance of the detection from the track's predicted
     position under ``P_pos + sigma(Z)^2 I`` below ``gate_chi2`` (pairs outside are
     forbidden to the Hungarian step), instead of ``1 - cost >= 0.15``: the predicted
     box of a small fast ball rarely overlaps its detection even when the prediction
     is right, so the published test starts a new track every frame;
  2. *P0* of velocity and acceleration is a thrown ball's prior (15 m/s, 20 m/s^2)
     instead of 5000 mm^2/s^2 (7 cm/s): with the published P0 the second update sets
     the velocity to about 0.1 % of the ball's (gain dt P0 / (P0 + Q + R) per frame
     of displacement), so a new track predicts no motion and the gate (or the IoU)
     loses the ball at its next frame;
  3. the detection that starts a track counts as its first hit (``birth_hit``), so a
     ball seen on consecutive frames is reported at its minHits-th frame (the public
     code: the minHits+1-th);
  4. the tracker runs on every frame (``track_empty_frames``): with a fixed dt and
     calls only on frames with boxes, a stray box a second earlier survived as a
     track and captured the ball;
  5. a box whose central half has no valid depth (the stereo drops a small fast ball
     in about a third of the frames) updates a gated track as a bearing-only
     measurement: placed on its ray at the track's predicted camera depth, with
     ``depthless_sigma_m`` of noise along the ray (so the range stays the
     prediction's); it is not a measured 3D point; the public code drops it (its node
     returns 10 m). Unmatched, it starts a bearing-only track (``depthless_birth``) at
     the range of the ball's apparent size, never reported before its measured points
     and restarted at its first one, so the hit streak counts from the first frame the
     ball is seen;
  6. a track is reported once it also has ``min_measured = 2`` measured 3D points
     (bearing-only hits alone leave its range and velocity unknown).
- **Prediction**: ``idealised`` (default) — a fixed-gravity ballistic least-squares
  fit of ``p0, v0`` over the track's measured 3D history (as FAST-Dynamic-Vision
  does), 15 steps of 0.2 s; ``sigma_m`` is the fit's own std (:func:`fit_sigma`, the
  measurement std of the gate's model at the track's range). ``as_coded`` — the public
  code's ``TrajactoryGenerator``: ``p_{i} = p_{i-1} + v dt + a dt^2 / 2`` with ``v``
  *not* updated inside the loop (gravity drop underestimated) and ``a`` the filter's
  estimate; ``sigma_m`` is the square root of the largest eigenvalue of the filter's
  predicted position covariance (``P <- F P F^T + Q`` for ``round(s / dt)`` steps), in
  metres.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from dodgelab.config import BaselineConfig
from dodgelab.detlinalg import dot, inv, matmul, norm3, svd
from dodgelab.perception.ball_detector import (
    LABEL,
    BallBox,
    BallDetector,
    ColourBallDetector,
    box_depth,
    box_iou,
    make_detector,
    size_consistent,
)
from dodgelab.threat.ballistic import predict, predict_velocity
from dodgelab.types import CameraModel, RgbdFrame

__all__ = ["LABEL", "BallDetection", "BallOutput", "BallPerception", "BallThreat", "BallTrack",
           "CaKalman", "Sort3D", "ballistic_fit", "predict_as_coded", "predict_idealised"]

#: Published state layout (sort_ros TrackerState::fromMat).
IDX_P = np.array([0, 1, 2])
IDX_AREA, IDX_ASPECT = 3, 4
IDX_V = np.array([5, 6, 7])
IDX_VAREA, IDX_VASPECT = 8, 9
IDX_A = np.array([10, 11, 12])
STATE_NUM, MEASURE_NUM = 13, 5
#: The position/velocity/acceleration block (decoupled from area/aspect: F, Q, R, H
#: are block diagonal), used to propagate the prediction covariance cheaply.
IDX_PVA = np.concatenate([IDX_P, IDX_V, IDX_A])


# ---------------------------------------------------- machine-independent small algebra
# (everything on the replay's result path avoids BLAS/LAPACK: see dodgelab.detlinalg)


def _fsum(x: np.ndarray) -> float:
    """The correctly rounded sum (``math.fsum``): the same bits on every machine."""
    return math.fsum(np.asarray(x, float).ravel().tolist())


def _mean(x: np.ndarray) -> float:
    x = np.asarray(x, float).ravel()
    return _fsum(x) / len(x)


def largest_eig_psd(A: np.ndarray) -> float:
    """Largest eigenvalue of a symmetric positive semi-definite matrix: its largest
    singular value, by the Jacobi SVD of :mod:`dodgelab.detlinalg` (no LAPACK)."""
    A = np.asarray(A, float)
    if not np.all(np.isfinite(A)):
        return float("inf")
    return float(svd(A)[1][0])


def rigid_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform ``[R t; 0 1]``: ``[R^T  -R^T t; 0 1]``."""
    T = np.asarray(T, float)
    out = np.eye(4)
    Rt = np.ascontiguousarray(T[:3, :3].T)
    out[:3, :3] = Rt
    out[:3, 3] = -matmul(Rt, T[:3, 3])
    return out


# ------------------------------------------------------------------------ Kalman filter


def ca_transition(dt: float) -> np.ndarray:
    """F of the published constant-acceleration model (sort_ros Tracker.cpp):
    p += v dt + a dt^2/2, v += a dt, area += v_area dt, aspect += v_aspect dt."""
    F = np.eye(STATE_NUM)
    F[IDX_P, IDX_V] = dt
    F[IDX_P, IDX_A] = 0.5 * dt * dt
    F[IDX_V, IDX_A] = dt
    F[IDX_AREA, IDX_VAREA] = dt
    F[IDX_ASPECT, IDX_VASPECT] = dt
    return F


class CaKalman:
    """The linear Kalman filter of one track (cv::KalmanFilter semantics).

    predict: ``x <- F x``, ``P <- F P F^T + Q``; correct: ``K = P H^T (H P H^T + R)^-1``,
    ``x <- x + K (z - H x)``, ``P <- (I - K H) P``. The state starts at the first
    measurement (``x = [z, 0...]``) with ``P = P0`` (``p0 I``; the velocity and
    acceleration blocks ``p0_v I``, ``p0_a I`` when given).
    """

    def __init__(self, z0: np.ndarray, dt: float, q: float, r: float, p0: float,
                 p0_v: float | None = None, p0_a: float | None = None) -> None:
        self.F = ca_transition(dt)
        self.H = np.zeros((MEASURE_NUM, STATE_NUM))
        self.H[:, :MEASURE_NUM] = np.eye(MEASURE_NUM)
        self.Q = q * np.eye(STATE_NUM)
        self.R = r * np.eye(MEASURE_NUM)
        self.x = np.zeros(STATE_NUM)
        self.x[:MEASURE_NUM] = np.asarray(z0, float)
        self.P = p0 * np.eye(STATE_NUM)
        if p0_v:  # a thrown ball's velocity prior instead of the published 5000 (filter units)
            self.P[IDX_V, IDX_V] = p0_v
        if p0_a:
            self.P[IDX_A, IDX_A] = p0_a

    def predict(self) -> np.ndarray:
        """Propagate one step; returns the predicted state."""
        self.x = matmul(self.F, self.x)
        self.P = matmul(matmul(self.F, self.P), self.F.T) + self.Q
        return self.x

    def update(self, z: np.ndarray, R: np.ndarray | None = None) -> np.ndarray:
        """Correct with measurement ``z`` (5,) (noise ``R``, default the filter's);
        returns the posterior state."""
        HP = matmul(self.H, self.P)
        S = matmul(HP, self.H.T) + (self.R if R is None else R)
        K = matmul(inv(S), HP).T  # P H^T S^-1 (S, P symmetric)
        self.x = self.x + matmul(K, np.asarray(z, float) - matmul(self.H, self.x))
        self.P = matmul(np.eye(STATE_NUM) - matmul(K, self.H), self.P)
        return self.x

    def position_sigma(self, steps: np.ndarray) -> np.ndarray:
        """sqrt(largest eigenvalue) of the position covariance predicted ``steps`` (k,)
        filter steps ahead (``P <- F P F^T + Q`` without updates), in filter units."""
        F = self.F[np.ix_(IDX_PVA, IDX_PVA)]
        Q = self.Q[np.ix_(IDX_PVA, IDX_PVA)]
        P = self.P[np.ix_(IDX_PVA, IDX_PVA)].copy()
        steps = np.asarray(steps, int)
        out = np.empty(len(steps))
        n = 0
        for i in np.argsort(steps, kind="stable"):
            while n < steps[i]:
                P = matmul(matmul(F, P), F.T) + Q
                n += 1
            out[i] = math.sqrt(max(largest_eig_psd(P[:3, :3]), 0.0))
        return out


# ------------------------------------------------------------------------------- data


@dataclass
class BallDetection:
    """One detector box of a frame: its depth (NaN if none valid), its world point
    (None when not lifted) and, if not lifted, why (``no_depth``, ``size``, ``no_pose``)."""

    box: BallBox
    depth_m: float
    p_world: np.ndarray | None
    reason: str | None = None


@dataclass
class BallTrack:
    """A confirmed 3D-SORT track after this frame's update (SI units, world frame)."""

    track_id: int
    p: np.ndarray  # (3,) m
    v: np.ndarray  # (3,) m/s
    a: np.ndarray  # (3,) m/s^2
    P_pos: np.ndarray  # (3, 3) m^2, the filter's position covariance
    hits: int
    age: int  # tracker calls since creation
    hit_streak: int


@dataclass(frozen=True, eq=False)
class BallThreat:
    """A predicted ball trajectory (one confirmed track at one perception step).

    ``t_s`` (N,) absolute trial times (the detection time first), ``p`` (N, 3) and
    ``v`` (N, 3) predicted positions and velocities, ``sigma_m`` (N,) position std
    from the filter's predicted covariance (grows with prediction time).
    ``created_s`` is the perception time of the frame that produced it. The confirmed
    track it came from rides along for scoring and display: ``track_p``/``track_v``
    (3,) the filter's posterior position/velocity (m, m/s), ``track_cov`` (3, 3) its
    position covariance (m^2), ``hits`` and ``box`` (x1, y1, x2, y2 px) of the
    detection that updated it this frame (None when unknown).
    """

    created_s: float
    track_id: int
    t_s: np.ndarray
    p: np.ndarray
    v: np.ndarray
    sigma_m: np.ndarray
    mode: str = "as_coded"
    track_p: np.ndarray | None = None
    track_v: np.ndarray | None = None
    track_cov: np.ndarray | None = None
    hits: int = 0
    box: tuple[float, float, float, float] | None = None


@dataclass
class BallOutput:
    """What the baseline's perception produced for one frame."""

    stamp_ns: int
    t: float  # s relative to t0
    detections: list[BallDetection] = field(default_factory=list)
    tracks: list[BallTrack] = field(default_factory=list)
    threats: list[BallThreat] = field(default_factory=list)
    timings_ms: dict[str, float] = field(default_factory=dict)
    skipped: str | None = None  # why the frame was unusable (no_rgb, no_depth, ...)
    label: str = LABEL

    @property
    def lifted(self) -> list[BallDetection]:
        """Detections with a world point."""
        return [d for d in self.detections if d.p_world is not None]


# ------------------------------------------------------------------------- prediction


def prediction_times(cfg: BaselineConfig) -> np.ndarray:
    """Offsets (s) of the prediction samples: 0 (the detection) and 15 x 0.2 s."""
    return np.arange(cfg.predict_steps + 1) * cfg.predict_dt_s


def predict_as_coded(p: np.ndarray, v: np.ndarray, a: np.ndarray, dt: float,
                     steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The public code's ``TrajactoryGenerator``: ``p_i = p_{i-1} + v dt + a dt^2/2``
    for i = 1..steps with ``v`` never updated; returns (p (steps+1, 3), v (steps+1, 3))
    including i = 0, the velocity constant as coded."""
    i = np.arange(steps + 1)[:, None]
    P = np.asarray(p, float) + i * (np.asarray(v, float) * dt + 0.5 * np.asarray(a, float) * dt
                                    * dt)
    return P, np.broadcast_to(np.asarray(v, float), P.shape).copy()


def ballistic_fit(t: np.ndarray, p: np.ndarray, t_ref: float,
                  g: float = 9.81) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares ``p0, v0`` of ``p(t) = p0 + v0 s - g s^2 e_z / 2``, ``s = t - t_ref``,
    over the samples ``t`` (n,), ``p`` (n, 3); n >= 2 (FAST-Dynamic-Vision's fixed-g fit)."""
    s = np.asarray(t, float) - t_ref
    y = np.array(p, float)
    y[:, 2] += 0.5 * g * s * s
    # straight-line least squares per axis in centred form: v0 = S_sy / S_ss,
    # p0 = ybar - v0 sbar (no LAPACK: its last bits depend on the CPU's BLAS kernel)
    sbar = _mean(s)
    ybar = np.array([_mean(y[:, k]) for k in range(3)])
    ds = s - sbar
    s_ss = _fsum(ds * ds)
    if s_ss <= 0.0:  # all samples at one time: the mean, no velocity
        return ybar, np.zeros(3)
    v0 = np.array([_fsum(ds * (y[:, k] - ybar[k])) for k in range(3)]) / s_ss
    return ybar - v0 * sbar, v0


def fit_sigma(s_hist: np.ndarray, s: np.ndarray, sigma_m: float) -> np.ndarray:
    """Position std of the fixed-g fit :func:`ballistic_fit` at offsets ``s`` (n,) from
    its ``t_ref``, given the sample offsets ``s_hist`` (k,) and an isotropic measurement
    std ``sigma_m``: ``sigma_m sqrt([1 s] (A^T A)^-1 [1 s]^T)``, ``A = [1 s_hist]``."""
    # [1 s] (A^T A)^-1 [1 s]^T = 1/n + (s - sbar)^2 / S_ss (the centred closed form)
    sh = np.asarray(s_hist, float)
    n = len(sh)
    sbar = _mean(sh)
    s_ss = _fsum((sh - sbar) * (sh - sbar))
    s = np.asarray(s, float)
    if s_ss <= 0.0:
        return np.full(len(s), np.inf)
    q = 1.0 / n + (s - sbar) * (s - sbar) / s_ss
    return sigma_m * np.sqrt(np.maximum(q, 0.0))


def predict_idealised(p0: np.ndarray, v0: np.ndarray, s: np.ndarray,
                      g: float = 9.81) -> tuple[np.ndarray, np.ndarray]:
    """Ballistic positions and velocities at offsets ``s`` (n,) from the fit's t_ref (eq. 2)."""
    s = np.asarray(s, float).reshape(-1)
    return predict(p0, v0, s, g), predict_velocity(v0, s, g)


# ---------------------------------------------------------------------------- 3D-SORT


def hs_histogram(hsv: np.ndarray, x1: int, y1: int, w: int, h: int,
                 bins: tuple[int, int]) -> np.ndarray | None:
    """H-S histogram (public code's compareFeature bins/ranges) of a ROI, None if empty."""
    H, W = hsv.shape[:2]
    x2, y2 = min(W, x1 + w), min(H, y1 + h)
    x1, y1 = max(0, x1), max(0, y1)
    if x2 <= x1 or y2 <= y1:
        return None
    roi = np.ascontiguousarray(hsv[y1:y2, x1:x2])
    return cv2.calcHist([roi], [0, 1], None, list(bins), [0, 180, 0, 256])


def hist_distance(hsv: np.ndarray, pred: BallBox, det: BallBox, bins: tuple[int, int]) -> float:
    """Bhattacharyya distance of the two boxes' H-S histograms in the current image; as in
    the public code a predicted box wholly outside the image gives 0."""
    H, W = hsv.shape[:2]
    px1, py1 = int(pred.x1), int(pred.y1)
    pw, ph = int(pred.width) + 1, int(pred.height) + 1
    if px1 + pw < 1 or py1 + ph < 1 or px1 > W or py1 > H:
        return 0.0
    h1 = hs_histogram(hsv, max(px1, 1), max(py1, 1), pw, ph, bins)
    h2 = hs_histogram(hsv, int(det.x1), int(det.y1), int(det.width), int(det.height), bins)
    if h1 is None or h2 is None:
        return 1.0
    return float(cv2.compareHist(h1, h2, cv2.HISTCMP_BHATTACHARYYA))


@dataclass
class _Tracker:
    """One 3D-SORT track (sort_ros Tracker): filter, counters, measured history."""

    kf: CaKalman
    track_id: int
    time_since_update: int = 0
    hits: int = 0
    hit_streak: int = 0
    age: int = 0
    hist_t: list[float] = field(default_factory=list)
    hist_p: list[np.ndarray] = field(default_factory=list)
    box: BallBox | None = None  # the detection of its last update

    def predict(self) -> np.ndarray:
        if self.time_since_update > 0:
            self.hit_streak = 0
        self.time_since_update += 1
        self.age += 1
        return self.kf.predict()

    def update(self, z: np.ndarray, t: float, p_world: np.ndarray, keep: int,
               R: np.ndarray | None = None) -> None:
        """A hit; ``R`` given: a bearing-only pseudo-measurement, not remembered as a
        measured 3D point."""
        self.kf.update(z, R)
        if R is None:
            self.hit(t, p_world, keep)
        else:
            self.time_since_update = 0
            self.hits += 1
            self.hit_streak += 1

    def hit(self, t: float, p_world: np.ndarray, keep: int) -> None:
        """Count a hit with the measured point ``p_world`` (the filter already holds it)."""
        self.time_since_update = 0
        self.hits += 1
        self.hit_streak += 1
        self.remember(t, p_world, keep)

    def remember(self, t: float, p_world: np.ndarray, keep: int) -> None:
        self.hist_t.append(t)
        self.hist_p.append(np.asarray(p_world, float))
        if len(self.hist_t) > keep:
            del self.hist_t[0], self.hist_p[0]


def project_box(p_world: np.ndarray, area: float, aspect: float, camera: CameraModel,
                T_cam_world: np.ndarray) -> BallBox | None:
    """The box of a track state in the current image (sort_ros SortRect::fromTrackerState);
    None behind the camera."""
    pc = matmul(T_cam_world[:3, :3], np.asarray(p_world, float)) + T_cam_world[:3, 3]
    if pc[2] <= 1e-6:
        return None
    u = camera.fx * pc[0] / pc[2] + camera.cx
    v = camera.fy * pc[1] / pc[2] + camera.cy
    if area > 0 and aspect > 0:
        w = math.sqrt(area * aspect)
        h = area / w
    else:
        w = h = 0.0
    return BallBox(u - 0.5 * w, v - 0.5 * h, u + 0.5 * w, v + 0.5 * h, 1.0)


class Sort3D:
    """3D-SORT (sort_ros Sort::update) over world-frame detections; see module doc."""

    def __init__(self, cfg: BaselineConfig) -> None:
        self.cfg = cfg
        self.trackers: list[_Tracker] = []
        self._next_id = 1

    def _measurement(self, box: BallBox, p_world: np.ndarray) -> np.ndarray:
        u = self.cfg.kf_length_unit_m
        return np.array([*(np.asarray(p_world, float) / u), box.width * box.height,
                         box.width / max(box.height, 1e-9)])

    def _kf(self, box: BallBox, p_world: np.ndarray) -> CaKalman:
        """A new track's filter at the measured point ``p_world`` (m)."""
        c = self.cfg
        u = c.kf_length_unit_m
        p0_v = (c.kf_p0_v_mps / u) ** 2 if c.kf_p0_v_mps > 0 else None
        p0_a = (c.kf_p0_a_mps2 / u) ** 2 if c.kf_p0_a_mps2 > 0 else None
        return CaKalman(self._measurement(box, p_world), c.kf_dt_s, c.kf_q, c.kf_r, c.kf_p0,
                        p0_v, p0_a)

    def _new(self, box: BallBox, p_world: np.ndarray, t: float) -> None:
        c = self.cfg
        tr = _Tracker(self._kf(box, p_world), self._next_id)
        tr.box = box
        if c.birth_hit:
            tr.hits = tr.hit_streak = 1
        tr.remember(t, p_world, c.fit_max_points)
        self._next_id += 1
        self.trackers.append(tr)

    def _new_bearing(self, box: BallBox, ray: np.ndarray, origin: np.ndarray,
                     fx: float) -> None:
        """A bearing-only track from a box without depth: at the range of the ball's
        apparent size, ``Z = fx d / min(w, h)`` along its ray, with ``(size_range_sigma_frac
        Z)^2`` of extra position variance along the ray; no measured 3D point (it is
        re-initialised at its first one and reported only after ``min_measured``)."""
        c = self.cfg
        u = c.kf_length_unit_m
        Z = fx * c.ball_diameter_m / max(min(box.width, box.height), 1.0)
        ray = np.asarray(ray, float)
        kf = self._kf(box, np.asarray(origin, float) + Z * ray)
        d = ray / max(norm3(ray), 1e-12)
        sr = c.size_range_sigma_frac * Z * norm3(ray) / u  # the range std, filter units
        kf.P[np.ix_(IDX_P, IDX_P)] += sr * sr * np.outer(d, d)
        tr = _Tracker(kf, self._next_id)
        tr.box = box
        if c.birth_hit:
            tr.hits = tr.hit_streak = 1
        self._next_id += 1
        self.trackers.append(tr)

    def cost_matrix(self, pred: list[BallBox | None], dets: list[BallBox],
                    hsv: np.ndarray | None) -> np.ndarray:
        """``0.9 (1 - IoU) + 0.2 d_B`` for every (track, detection) pair."""
        c = self.cfg
        C = np.empty((len(pred), len(dets)))
        bins = (c.hist_h_bins, c.hist_s_bins)
        for i, pb in enumerate(pred):
            for j, db in enumerate(dets):
                iou = box_iou(pb, db) if pb is not None else 0.0
                dh = hist_distance(hsv, pb, db, bins) if (hsv is not None and pb is not None) \
                    else (0.0 if pb is None else 1.0)
                C[i, j] = c.w_iou * (1.0 - iou) + c.w_hist * dh
        return C

    def _ray_noise(self, ray: np.ndarray) -> np.ndarray:
        """Measurement noise of a point placed on ``ray`` at a predicted range: the
        published R, plus ``depthless_sigma_m^2`` along the ray (filter units)."""
        c = self.cfg
        R = c.kf_r * np.eye(MEASURE_NUM)
        d = np.asarray(ray, float) / max(norm3(ray), 1e-12)
        R[:3, :3] += (c.depthless_sigma_m / c.kf_length_unit_m) ** 2 * np.outer(d, d)
        return R

    def gate(self, tr: _Tracker, p: np.ndarray, z_cam: float) -> float:
        """Squared Mahalanobis distance of world point ``p`` (m) from the track's predicted
        position, ``S = P_pos + sigma(Z)^2 I`` with ``sigma(Z) = gate_sigma_m +
        gate_sigma_per_m2 Z^2`` (the measurement's error at camera depth ``Z``)."""
        c = self.cfg
        u = c.kf_length_unit_m
        e = np.asarray(p, float) - tr.kf.x[IDX_P] * u
        sig = c.gate_sigma_m + c.gate_sigma_per_m2 * max(float(z_cam), 0.0) ** 2
        S = tr.kf.P[np.ix_(IDX_P, IDX_P)] * (u * u) + sig * sig * np.eye(3)
        return dot(e, matmul(inv(S), e))

    def update(self, dets: list[tuple], t: float, hsv: np.ndarray | None,
               camera: CameraModel | None, T_world_cam: np.ndarray | None) -> list[_Tracker]:
        """One tracker call with this frame's detections ``[(box, p_world)]`` or
        ``[(box, p_world | None, ray_world)]`` (``p_world`` None: no valid depth; ``ray``
        the unit-depth ray of the box centre in the world, camera-frame z = 1); returns
        the confirmed trackers (updated now, hit streak >= minHits).

        ``assoc = "published"``: Hungarian on ``0.9 (1 - IoU) + 0.2 d_B`` between each
        track's predicted box and each detection, a pair kept when ``1 - cost >=
        match_threshold`` (sort_ros). ``assoc = "gated"``: the same cost, with pairs
        outside the 3D gate (:meth:`gate` >= ``gate_chi2``) forbidden, and every assigned
        pair inside the gate kept. A detection without depth is placed, for each track,
        on its ray at the track's predicted camera depth (``depthless_update``); it can
        update a track but never start one.
        """
        c = self.cfg
        u = c.kf_length_unit_m
        norm = [(d[0], d[1], d[2] if len(d) > 2 else None) for d in dets]
        usable = [d for d in norm if d[1] is not None
                  or (c.depthless_update and d[2] is not None and c.assoc == "gated")]
        if not self.trackers:
            for box, p, ray in usable:
                if p is not None:
                    self._new(box, p, t)
                elif c.depthless_birth and camera is not None and T_world_cam is not None:
                    self._new_bearing(box, ray, T_world_cam[:3, 3], camera.fx)
            return []
        T_cw = rigid_inverse(T_world_cam) if T_world_cam is not None else None
        pred: list[BallBox | None] = []
        for tr in self.trackers:
            x = tr.predict()
            if camera is None or T_cw is None:
                pred.append(None)
                continue
            pred.append(project_box(x[IDX_P] * u, max(float(x[IDX_AREA]), 0.0),
                                    float(x[IDX_ASPECT]), camera, T_cw))
        unmatched = set(range(len(usable)))
        if usable:
            C = self.cost_matrix(pred, [b for b, _, _ in usable], hsv)
            pts: dict[tuple[int, int], np.ndarray] = {}
            if c.assoc == "gated":
                o = T_world_cam[:3, 3] if T_world_cam is not None else np.zeros(3)
                zc = T_world_cam[:3, 2] if T_world_cam is not None else np.array([0, 0, 1.0])
                ok = np.zeros(C.shape, bool)
                for i, tr in enumerate(self.trackers):
                    p_hat = tr.kf.x[IDX_P] * u
                    z_hat = dot(zc, p_hat - o)
                    for j, (_box, p, ray) in enumerate(usable):
                        if p is None:  # on the ray, at the track's predicted depth
                            if z_hat <= 0:
                                continue
                            p = o + z_hat * np.asarray(ray, float)
                        z = dot(zc, p - o)
                        if self.gate(tr, p, z) < c.gate_chi2:
                            ok[i, j] = True
                            pts[(i, j)] = p
                C = np.where(ok, C, C + 1e3)  # forbidden unless nothing else is possible
            rows, cols = linear_sum_assignment(C)
            for i, j in zip(rows, cols, strict=True):
                if c.assoc == "gated":
                    keep = (int(i), int(j)) in pts
                else:  # public code: 1 - cost < thr rejects
                    keep = 1.0 - C[i, j] >= c.match_threshold and usable[j][1] is not None
                if keep:
                    box, p, ray = usable[j]
                    R = None
                    if p is None:  # bearing only: the range stays the prediction's
                        R = self._ray_noise(ray)
                    p = pts.get((int(i), int(j)), p)
                    tr = self.trackers[i]
                    if R is None and not tr.hist_t:  # a bearing-only track's first 3D point:
                        tr.kf = self._kf(box, p)  # restart its filter there, keep its hits
                        tr.hit(t, p, c.fit_max_points)
                    else:
                        tr.update(self._measurement(box, p), t, p, c.fit_max_points, R)
                    tr.box = box
                    unmatched.discard(int(j))
        for j in sorted(unmatched):
            if usable[j][1] is not None:
                self._new(usable[j][0], usable[j][1], t)
            elif c.depthless_birth and camera is not None and T_world_cam is not None:
                self._new_bearing(usable[j][0], usable[j][2], T_world_cam[:3, 3], camera.fx)
        self.trackers = [tr for tr in self.trackers if tr.time_since_update <= c.max_age]
        return [tr for tr in self.trackers
                if tr.time_since_update < 1 and tr.hit_streak >= c.min_hits
                and len(tr.hist_t) >= min(c.min_measured, c.fit_max_points)]


# ------------------------------------------------------------------------- perception


class BallPerception:
    """Stateful baseline perception over a time-ordered frame stream.

    ``BallPerception(config, t0_ns)``; call :meth:`step` once per frame in stamp order
    with the camera (UAV) velocity in the world frame, or None (then no
    back-extrapolation). ``detector`` overrides the configured one.
    """

    label = LABEL

    def __init__(self, config: BaselineConfig | None, t0_ns: int,
                 detector: BallDetector | None = None) -> None:
        self.cfg = config or BaselineConfig()
        if self.cfg.prediction not in ("as_coded", "idealised"):
            from dodgelab.errors import ConfigError
            raise ConfigError(f"baseline.prediction must be 'as_coded' or 'idealised', "
                              f"not {self.cfg.prediction!r}")
        if self.cfg.assoc not in ("gated", "published"):
            from dodgelab.errors import ConfigError
            raise ConfigError(f"baseline.assoc must be 'gated' or 'published', "
                              f"not {self.cfg.assoc!r}")
        self.t0_ns = int(t0_ns)
        self.detector = detector or make_detector(self.cfg)
        self.sort = Sort3D(self.cfg)
        self.skip_counts: dict[str, int] = {}

    def reset(self) -> None:
        """Forget every track (new trial)."""
        self.sort = Sort3D(self.cfg)
        self.skip_counts = {}

    def _skip(self, out: BallOutput, why: str) -> BallOutput:
        out.skipped = why
        self.skip_counts[why] = self.skip_counts.get(why, 0) + 1
        return out

    def lift(self, box: BallBox, depth: float, camera: CameraModel, T_world_cam: np.ndarray,
             uav_velocity: np.ndarray | None) -> np.ndarray:
        """Box centre + depth -> camera -> world, pose translation back-extrapolated by
        ``-v dt`` (``dt = pose_dt_s``)."""
        u, v = box.center
        pc = np.array([(u - camera.cx) * depth / camera.fx, (v - camera.cy) * depth / camera.fy,
                       depth])
        R, o = T_world_cam[:3, :3], T_world_cam[:3, 3].copy()
        if uav_velocity is not None and self.cfg.pose_dt_s:
            vel = np.asarray(uav_velocity, float).reshape(3)
            if np.all(np.isfinite(vel)):
                o -= vel * self.cfg.pose_dt_s
        return matmul(R, pc) + o

    @staticmethod
    def ray(box: BallBox, camera: CameraModel, T_world_cam: np.ndarray) -> np.ndarray:
        """The box centre's ray in the world, scaled to camera-frame depth 1."""
        u, v = box.center
        return matmul(T_world_cam[:3, :3], np.array([(u - camera.cx) / camera.fx,
                                                     (v - camera.cy) / camera.fy, 1.0]))

    def step(self, frame: RgbdFrame, uav_velocity: np.ndarray | None = None) -> BallOutput:
        """Detect, lift, track and predict on one frame (never raises on missing data:
        an unusable frame gives ``skipped`` and no detection)."""
        c = self.cfg
        t = (int(frame.stamp_ns) - self.t0_ns) * 1e-9
        out = BallOutput(int(frame.stamp_ns), t,
                         timings_ms={"detect": 0.0, "depth": 0.0, "track": 0.0, "predict": 0.0})
        rgb = frame.rgb
        if rgb is None or rgb.ndim != 3 or rgb.size == 0:
            return self._skip(out, "no_rgb")
        t0 = time.perf_counter()
        boxes = self.detector(rgb)
        t1 = time.perf_counter()
        out.timings_ms["detect"] = (t1 - t0) * 1e3
        if frame.depth_m is None:
            out.detections = [BallDetection(b, float("nan"), None, "no_depth") for b in boxes]
            return self._skip(out, "no_depth")
        cam, T = frame.camera, frame.T_world_cam
        check_size = isinstance(self.detector, ColourBallDetector)
        lifted: list[tuple[BallBox, np.ndarray | None, np.ndarray | None]] = []
        for b in boxes:
            d = box_depth(frame.depth_m, b, c)
            det = BallDetection(b, d, None)
            if not np.isfinite(d):
                det.reason = "no_depth"
                if c.depthless_update and cam is not None and T is not None:
                    lifted.append((b, None, self.ray(b, cam, T)))
            elif cam is None or T is None:
                det.reason = "no_pose"
            elif check_size and not size_consistent(b, d, cam.fx, c):
                det.reason = "size"
            else:
                det.p_world = self.lift(b, d, cam, T, uav_velocity)
                lifted.append((b, det.p_world, None))
            out.detections.append(det)
        t2 = time.perf_counter()
        out.timings_ms["depth"] = (t2 - t1) * 1e3
        if cam is None or T is None:
            return self._skip(out, "no_camera" if cam is None else "no_pose")
        if not lifted and not c.track_empty_frames:
            return out  # the published node publishes nothing: no tracker call
        hsv = cv2.cvtColor(np.ascontiguousarray(rgb, dtype=np.uint8), cv2.COLOR_RGB2HSV)
        confirmed = self.sort.update(lifted, t, hsv, cam, T)
        t3 = time.perf_counter()
        out.timings_ms["track"] = (t3 - t2) * 1e3
        for tr in confirmed:
            out.tracks.append(self._track(tr))
            th = self._threat(tr, t, T[:3, 3])
            if th is not None:
                out.threats.append(th)
        out.timings_ms["predict"] = (time.perf_counter() - t3) * 1e3
        return out

    def _track(self, tr: _Tracker) -> BallTrack:
        u = self.cfg.kf_length_unit_m
        x, P = tr.kf.x, tr.kf.P
        return BallTrack(tr.track_id, x[IDX_P] * u, x[IDX_V] * u, x[IDX_A] * u,
                         P[np.ix_(IDX_P, IDX_P)] * (u * u), tr.hits, tr.age, tr.hit_streak)

    def _threat(self, tr: _Tracker, t: float, cam_o: np.ndarray | None = None
                ) -> BallThreat | None:
        c = self.cfg
        u = c.kf_length_unit_m
        s = prediction_times(c)
        x = tr.kf.x
        steps = np.rint(s / c.kf_dt_s).astype(int)
        sigma = tr.kf.position_sigma(steps) * u
        if c.prediction == "idealised":
            if len(tr.hist_t) >= max(2, c.fit_min_points):
                ht = np.array(tr.hist_t)
                p0, v0 = ballistic_fit(ht, np.array(tr.hist_p), t, c.gravity)
                # the fit's own std: sigma_m^2 [1 s] (A^T A)^-1 [1 s]^T per axis, sigma_m the
                # measurement std at the track's range (the gate's model)
                Z = norm3(p0 - cam_o) if cam_o is not None else 0.0
                sigma = fit_sigma(ht - t, s, c.gate_sigma_m + c.gate_sigma_per_m2 * Z * Z)
            else:  # too few measured 3D points yet: the filter's p, v under fixed gravity
                p0, v0 = x[IDX_P] * u, x[IDX_V] * u
            P, V = predict_idealised(p0, v0, s, c.gravity)
        else:
            P, V = predict_as_coded(x[IDX_P] * u, x[IDX_V] * u, x[IDX_A] * u, c.predict_dt_s,
                                    c.predict_steps)
        b = tr.box
        return BallThreat(float(t), tr.track_id, t + s, P, V, sigma, c.prediction,
                          track_p=x[IDX_P] * u, track_v=x[IDX_V] * u,
                          track_cov=tr.kf.P[np.ix_(IDX_P, IDX_P)] * (u * u), hits=tr.hits,
                          box=None if b is None else (b.x1, b.y1, b.x2, b.y2))
