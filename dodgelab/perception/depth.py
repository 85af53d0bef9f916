"""Depth of 2D keypoints and their back-projection to the world (§III-A-1, eq. 1).

Spatial rule (``window_depth``): take the ``w x w`` window of the aligned depth image
centred on the nearest pixel of ``(u, v)``, clipped to the image. Pixels that are 0,
non-finite or outside ``[d_min, d_max]`` are invalid. Of the valid ones keep those with
``|d - med| <= k * max(1.4826 * MAD, mad_floor)`` (median +- k robust sigma) and return
their mean; the keypoint is *unreliable* when fewer than ``min_valid_fraction`` of the
window's in-image pixels survive. A centre pixel outside the image is invalid.
At a limb edge the window holds two depth modes, the limb and what lies behind it: with
``near_gap_m > 0``, when the widest gap between the window's sorted valid depths exceeds
it and the near side holds at least ``near_min_fraction`` of them, the far side is
dropped first (a keypoint is on the body, not on the wall behind it). A smaller gap
(``layer_gap_m`` < gap <= ``near_gap_m``) with both sides holding ``near_min_fraction``
is two layers of the body, e.g. a hand passing over the wrist: the median would jump to
the hand once it covers half the window, so the side nearer the depth the joint's track
predicts (``d_hint``) is kept. The reliability fraction is still counted against the
whole window.

Temporal rule (``DepthTemporalGate``): per joint track, a depth differing from the
previous valid one by more than ``max_jump + max_rate * (t - t_prev)`` is discarded (the
longer since the last valid depth, the farther the joint may have moved); after ``max_rejects``
consecutive discards the new depth is accepted as the new level (so one bad first
value cannot lock a track out), and a previous value older than ``max_age_s`` is not
compared against.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dodgelab.detlinalg import inv, matmul

#: Reasons a keypoint depth is rejected (``DepthResult.reason`` codes).
OK, OUTSIDE_IMAGE, NO_VALID_DEPTH, UNRELIABLE, TEMPORAL_JUMP, LOW_SCORE = 0, 1, 2, 3, 4, 5
REASON_NAMES: dict[int, str] = {
    OK: "ok", OUTSIDE_IMAGE: "outside_image", NO_VALID_DEPTH: "no_depth",
    UNRELIABLE: "depth_unreliable", TEMPORAL_JUMP: "temporal_jump", LOW_SCORE: "low_score",
}
_MAD_TO_SIGMA = 1.4826  # MAD of a Gaussian times this is its sigma

_offsets_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _window_offsets(w: int) -> tuple[np.ndarray, np.ndarray]:
    if w not in _offsets_cache:
        r = np.arange(w) - (w - 1) // 2
        dv, du = np.meshgrid(r, r, indexing="ij")
        _offsets_cache[w] = (dv.ravel(), du.ravel())
    return _offsets_cache[w]


@dataclass
class DepthResult:
    """Depth per keypoint: ``d`` (M,) metres (NaN when invalid), ``valid`` (M,), ``reason`` (M,)."""

    d: np.ndarray
    valid: np.ndarray
    reason: np.ndarray


def _median_sorted(x_sorted: np.ndarray, n: np.ndarray, start: np.ndarray | int = 0
                   ) -> np.ndarray:
    """Row medians of NaN-padded rows already sorted ascending (NaNs last), of the ``n``
    valid values from index ``start`` on in each row (a row with none gives its last
    column)."""
    rows = np.arange(x_sorted.shape[0])
    last = x_sorted.shape[1] - 1
    lo = np.minimum(start + np.maximum((n - 1) // 2, 0), last)
    hi = np.minimum(start + np.maximum(n // 2, 0), last)
    return 0.5 * (x_sorted[rows, lo] + x_sorted[rows, hi])


def _widest_gap(x_sorted: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each row's widest gap between consecutive sorted valid depths (NaNs last):
    ``(gap, n_near, cut)``, ``n_near`` the values below it and ``cut`` the deepest of them."""
    gaps = np.diff(x_sorted, axis=1)  # NaN past the valid ones
    gaps = np.where(np.isfinite(gaps), gaps, -np.inf)
    k = np.argmax(gaps, axis=1)  # last near index
    rows = np.arange(x_sorted.shape[0])
    return gaps[rows, k], k + 1, x_sorted[rows, k]


def _drop(x: np.ndarray, good: np.ndarray, drop: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The window's values with ``drop`` removed: ``(x, good, n_good, x_sorted)``."""
    good = good & ~drop
    x = np.where(good, x, np.nan)
    return x, good, good.sum(axis=1), np.sort(x, axis=1)


def window_depth(
    depth_m: np.ndarray,
    uv: np.ndarray,
    window_px: int = 7,
    mad_k: float = 3.0,
    min_valid_fraction: float = 0.25,
    d_min: float = 0.3,
    d_max: float = 10.0,
    mad_floor: float = 0.01,
    near_gap_m: float = 0.0,
    near_min_fraction: float = 0.2,
    layer_gap_m: float = 0.0,
    d_hint: np.ndarray | None = None,
) -> DepthResult:
    """Robust window depth of each keypoint ``uv`` (M, 2) pixels in ``depth_m`` (H, W).

    See the module docstring for the rule. Vectorised over keypoints; NaN ``uv`` is
    reported as outside the image. ``d_hint`` (M,) is the depth each keypoint's track
    predicts (NaN where there is none), used with ``layer_gap_m > 0`` to pick a layer.
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    H, W = depth_m.shape
    M = uv.shape[0]
    with np.errstate(invalid="ignore"):
        finite = np.isfinite(uv).all(axis=1)
        uc = np.where(finite, np.rint(uv[:, 0]), -1).astype(np.int64)
        vc = np.where(finite, np.rint(uv[:, 1]), -1).astype(np.int64)
    inside = finite & (uc >= 0) & (uc < W) & (vc >= 0) & (vc < H)

    dv, du = _window_offsets(int(window_px))
    rr = vc[:, None] + dv[None, :]
    cc = uc[:, None] + du[None, :]
    in_img = (rr >= 0) & (rr < H) & (cc >= 0) & (cc < W) & inside[:, None]
    vals = depth_m[np.clip(rr, 0, H - 1), np.clip(cc, 0, W - 1)].astype(np.float64)
    good = in_img & np.isfinite(vals) & (vals >= d_min) & (vals <= d_max)
    x = np.where(good, vals, np.nan)

    n_img = in_img.sum(axis=1)
    n_good = good.sum(axis=1)
    xs = np.sort(x, axis=1)
    if near_gap_m > 0:
        # limb edge: the window straddles the limb and what is behind it. Split the sorted
        # depths at their widest gap; when that gap exceeds near_gap_m and the near side
        # holds at least near_min_fraction of the valid pixels, keep only the near side.
        gap, n_near, cut = _widest_gap(xs)
        split = (gap > near_gap_m) & (n_near >= np.maximum(near_min_fraction * n_good, 2))
        if split.any():
            x, good, n_good, xs = _drop(x, good, split[:, None] & (x > cut[:, None]))
    if layer_gap_m > 0 and d_hint is not None:
        # two layers (a hand or the other arm over the joint): the widest gap exceeds
        # layer_gap_m and each side holds near_min_fraction of the valid pixels. The
        # median jumps to whichever layer covers half the window; keep the layer whose
        # median is nearer the track's prediction instead.
        hint = np.asarray(d_hint, dtype=np.float64).reshape(M)
        gap, n_near, cut = _widest_gap(xs)
        n_far = n_good - n_near
        need = np.maximum(near_min_fraction * n_good, 2)
        two = np.isfinite(hint) & (gap > layer_gap_m) & (n_near >= need) & (n_far >= need)
        if two.any():
            med_near = _median_sorted(xs, n_near)
            med_far = _median_sorted(xs, n_far, start=n_near)  # the far side follows
            with np.errstate(invalid="ignore"):
                keep_far = np.abs(med_far - hint) < np.abs(med_near - hint)
            side = np.where(keep_far[:, None], x <= cut[:, None], x > cut[:, None])
            x, good, n_good, xs = _drop(x, good, two[:, None] & side)
    med = _median_sorted(xs, n_good)
    dev = np.abs(x - med[:, None])
    mad = _median_sorted(np.sort(dev, axis=1), n_good)
    tol = mad_k * np.maximum(_MAD_TO_SIGMA * mad, mad_floor)
    with np.errstate(invalid="ignore"):
        keep = good & (dev <= tol[:, None])
    n_keep = keep.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.where(keep, x, 0.0).sum(axis=1) / n_keep
    reliable = n_keep >= np.maximum(min_valid_fraction * n_img, 1)

    reason = np.full(M, OK, dtype=np.int8)
    reason[~reliable] = UNRELIABLE
    reason[n_good == 0] = NO_VALID_DEPTH
    reason[~inside] = OUTSIDE_IMAGE
    valid = reason == OK
    return DepthResult(d=np.where(valid, d, np.nan), valid=valid, reason=reason)


class DepthTemporalGate:
    """Temporal consistency of one joint set's depth (§III-A-1), vectorised over joints."""

    def __init__(self, n_joints: int, max_jump_m: float, max_rejects: int, max_age_s: float,
                 max_rate_mps: float = 0.0):
        self.max_jump_m = max_jump_m
        self.max_rate_mps = max_rate_mps
        self.max_rejects = max_rejects
        self.max_age_s = max_age_s
        self.d_prev = np.full(n_joints, np.nan)
        self.t_prev = np.full(n_joints, -np.inf)
        self.n_rejected = np.zeros(n_joints, dtype=np.int64)

    def apply(self, t: float, res: DepthResult) -> DepthResult:
        """Gate ``res`` (one entry per joint) at time ``t`` s; updates the state in place."""
        recent = (t - self.t_prev) <= self.max_age_s
        with np.errstate(invalid="ignore"):
            thr = self.max_jump_m + self.max_rate_mps * (t - self.t_prev)
            jump = res.valid & recent & (np.abs(res.d - self.d_prev) > thr)
        forced = jump & (self.n_rejected >= self.max_rejects)
        reject = jump & ~forced
        self.n_rejected = np.where(reject, self.n_rejected + 1, 0)
        accept = res.valid & ~reject
        self.d_prev = np.where(accept, res.d, self.d_prev)
        self.t_prev = np.where(accept, t, self.t_prev)
        reason = np.where(reject, TEMPORAL_JUMP, res.reason).astype(np.int8)
        return DepthResult(d=np.where(accept, res.d, np.nan), valid=accept, reason=reason)


def back_project(
    u: np.ndarray, v: np.ndarray, d: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray
) -> np.ndarray:
    """World points (..., 3) of pixels ``(u, v)`` at depth ``d`` (optical z, metres).

    Eq. 1: ``[x y z 1]^T = T_WC [d K^-1 [u v 1]^T ; 1]``. Broadcasts over ``u, v, d``.
    Lens distortion is not removed (the paper's eq. 1 uses K only).
    """
    u, v, d = np.broadcast_arrays(np.asarray(u, float), np.asarray(v, float), np.asarray(d, float))
    uv1 = np.stack([u, v, np.ones_like(u)], axis=-1)
    # products in a fixed order (dodgelab.detlinalg), not BLAS: same bits on every CPU
    p_cam = d[..., None] * matmul(uv1, inv(np.asarray(K, float)).T)
    T = np.asarray(T_world_cam, float)
    return matmul(p_cam, T[:3, :3].T) + T[:3, 3]
