"""Sensor models (pure array functions): D455-like depth and colour, detector, mocap."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.special import ndtr

from dodgelab.types import COCO17

#: Left/right COCO-17 pairs (for detector swaps).
LR_PAIRS = [(1, 2), (3, 4), (5, 6), (7, 8), (9, 10), (11, 12), (13, 14), (15, 16)]


@dataclass(frozen=True)
class DepthModel:
    """D455 depth: ``sigma_z = Z^2 s / (f B)`` from disparity noise ``s`` (px)."""

    f: float
    baseline: float = 0.095
    subpixel: float = 0.08
    steps: int = 32
    cell: int = 16
    z_min: float = 0.52
    z_max: float = 10.0
    static_frac: float = 0.0

    def sigma_z(self, z: np.ndarray) -> np.ndarray:
        """Standard deviation of depth (m) at depth ``z`` (m), before quantisation."""
        return z**2 * self.subpixel / (self.f * self.baseline)


def correlated_field(rng: np.random.Generator, h: int, w: int, cell: int,
                     scale: float = 1.0, static: np.ndarray | None = None,
                     static_frac: float = 0.0) -> np.ndarray:
    """Unit-variance (on average) Gaussian field correlated over ``cell`` pixels, times ``scale``.

    A coarse grid of iid normals (one per ``cell`` x ``cell`` block), bilinearly
    upsampled. Bilinear weights reduce the variance by (2/3)^2 on average over a cell,
    so the field is scaled by 3/2. The field is smooth anyway, so it is drawn at the
    coarse resolution and only upsampled (one cv2 pass); ``scale`` is applied on the
    coarse grid (bilinear interpolation is linear, so this is the same field).

    ``static`` (a coarse grid of iid normals of the same shape, drawn once per trial)
    takes the share ``static_frac`` of the variance: the coarse grid is
    ``sqrt(1 - f) fresh + sqrt(f) static``, still unit variance per cell.
    """
    gh, gw = max(h // cell, 1), max(w // cell, 1)
    g = rng.standard_normal((gh, gw)).astype(np.float32)
    if static is not None and static_frac > 0.0:
        g = (np.float32(np.sqrt(1.0 - static_frac)) * g
             + np.float32(np.sqrt(static_frac)) * static.astype(np.float32))
    g *= np.float32(1.5 * scale)
    return cv2.resize(g, (w, h), interpolation=cv2.INTER_LINEAR)


def static_grid(rng: np.random.Generator, h: int, w: int, cell: int) -> np.ndarray:
    """The per-trial frozen share of the stereo noise: a coarse grid of iid normals
    (``h // cell`` x ``w // cell``), fixed in image coordinates for a whole recording.

    The D4xx's projector is rigid with its imagers, so a surface at a given place in the
    image and depth carries the same dots from frame to frame and its matching error
    repeats: Intel's test methodology reports the spatial RMS error (one frame, plane
    fit) and the per-pixel temporal noise (across frames) as separate figures.
    """
    gh, gw = max(h // cell, 1), max(w // cell, 1)
    return rng.standard_normal((gh, gw)).astype(np.float32)


#: Horizontal kernels for the occlusion-shadow test: min over the K pixels to the right.
_RIGHT_KERNELS: dict[int, np.ndarray] = {}


def _right_min(x: np.ndarray, k: int) -> np.ndarray:
    """``min(x[:, u+1 : u+1+k])`` per pixel (``inf`` past the right edge), as one cv2 erode."""
    ker = _RIGHT_KERNELS.get(k)
    if ker is None:
        ker = np.ones((1, k + 1), np.uint8)
        ker[0, 0] = 0  # exclude the pixel itself
        _RIGHT_KERNELS[k] = ker
    # erode = running min; the default border is +max, so the edge never wins
    return cv2.erode(x, ker, anchor=(0, 0))


def depth_sensor(z: np.ndarray, ids: np.ndarray, dark: np.ndarray, m: DepthModel,
                 rng: np.random.Generator, noise: bool = True,
                 static: np.ndarray | None = None) -> np.ndarray:
    """True depth ``z`` (H,W, m, inf = nothing) -> recorded 16UC1 depth in mm (0 = invalid).

    Noise is added in disparity ``d = f B / Z``: stereo matching noise is correlated over
    the matching window (and the ASIC's spatial filter), so it is a smooth field of
    std ``s`` px correlated over ``m.cell`` px, not white per pixel, of which the share
    ``m.static_frac`` of the variance is the trial's frozen ``static`` grid (see
    :func:`static_grid`) and the rest is drawn afresh each frame; then disparity is
    quantised to 1/``m.steps`` px and depth to 1 mm. Holes: beyond range and below
    min-Z, the left invalid band (``u < f B / Z``), occlusion shadows (points the right
    imager cannot see), speckle at depth edges, dropouts on dark surfaces.
    ``noise=False`` gives the exact depth rounded to mm with the same range limits.

    Implementation (speed, same model): everything is one float32 disparity image
    ``d`` (0 where nothing is hit, so no inf/NaN special cases) and a handful of
    in-place/cv2 passes; quantised disparity is kept in units of 1/steps px so depth
    in mm is a single division ``f B steps 1000 / q``.
    """
    H, W = z.shape
    fB = np.float32(m.f * m.baseline)
    if not noise:
        finite = np.isfinite(z)
        zc = np.where(finite, z, np.float32(1e6)).astype(np.float32)
        valid = finite & (zc >= m.z_min) & (zc <= m.z_max)
        out = np.where(valid, np.round(zc * 1000.0), 0)
        return out.astype(np.uint16)
    z = np.ascontiguousarray(z, np.float32)
    valid = z >= np.float32(m.z_min)
    valid &= z <= np.float32(m.z_max)  # inf (nothing hit) fails here
    d = cv2.divide(float(fB), z)  # true disparity (px); fB / inf = 0
    # noisy disparity in 1/steps px, quantised: q = round(steps (d + s n)), n ~ field
    q = cv2.scaleAdd(d, float(m.steps), correlated_field(rng, H, W, m.cell,
                                                         m.subpixel * m.steps, static,
                                                         m.static_frac))
    np.rint(q, out=q)
    q = cv2.max(q, float(m.steps) * 1e-3)
    zmm = cv2.divide(float(fB) * m.steps * 1000.0, q)  # noisy depth, mm (float)
    u = np.arange(W, dtype=np.float32)[None, :]
    # left band: the right imager does not see these columns at this depth
    valid &= u >= d
    # occlusion shadow: a point is hidden from the right imager if some point to its right
    # projects at or left of it there (x_right = u - d). Only points within max(d) px can
    # (u' - u < d[u'] - d[u] - 0.5 <= max d), so the running min is a bounded window.
    xr = u - d
    k = max(1, int(np.ceil(float(d.max()) - 0.5)))
    xr_shift = xr - np.float32(0.5)
    valid &= ~(_right_min(xr, k) < xr_shift)
    # edge speckle: pixels next to a depth jump drop out or take the other side's depth;
    # |dZ| > 0.08 Z[next] is |d - d[next]| > 0.08 d in disparity (and true at hit/no-hit)
    jump = np.zeros((H, W), bool)
    dz = cv2.absdiff(d[:, 1:], d[:, :-1]) > np.float32(0.08) * d[:, :-1]
    jump[:, 1:] |= dz
    jump[:, :-1] |= dz
    dzv = cv2.absdiff(d[1:, :], d[:-1, :]) > np.float32(0.08) * d[:-1, :]
    jump[1:, :] |= dzv
    jump[:-1, :] |= dzv
    jump &= valid
    idx = np.flatnonzero(jump)
    if len(idx):
        r = rng.random(len(idx))
        drop = idx[r < 0.35]
        fly = idx[(r >= 0.35) & (r < 0.55)]
        flat = valid.reshape(-1)
        flat[drop] = False
        zf = zmm.reshape(-1)
        nb = np.minimum(fly + 1, H * W - 1)
        zf[fly] = 0.5 * (zf[fly] + zf[nb])  # flying pixels between fore- and background
    # dropouts: blobs on dark / low-texture surfaces, and rare ones anywhere
    blob = correlated_field(rng, H, W, 24)
    valid &= ~((dark & (blob > 0.3)) | (blob > 3.2))
    # round to mm with saturation (half to even, as np.round) in one pass, then mask
    out = cv2.multiply(zmm, 1.0, dtype=cv2.CV_16U)
    np.multiply(out, valid, out=out)
    return out


class NoiseBank:
    """Sensor noise drawn once per trial; frames take random crops of it.

    Drawing 0.9 M normals per frame costs ~10 ms; shifted crops of one larger field
    look independent frame to frame at a fraction of the cost. The noise is stored as
    its positive and negative parts in uint8 so a frame needs two saturating adds.
    ``sigma`` (DN) is read noise plus shot noise at a mid-grey level.
    """

    def __init__(self, rng: np.random.Generator, h: int, w: int, sigma: float, pad: int = 64):
        self.h, self.w, self.pad = h, w, pad
        self.rng = rng
        n = rng.standard_normal((h + pad, w + pad, 3), dtype=np.float32) * np.float32(sigma)
        n = np.round(n)
        self.pos = np.clip(n, 0, 255).astype(np.uint8)
        self.neg = np.clip(-n, 0, 255).astype(np.uint8)

    def sample(self) -> tuple[np.ndarray, np.ndarray]:
        oy, ox = self.rng.integers(0, self.pad, 2)
        sl = (slice(oy, oy + self.h), slice(ox, ox + self.w))
        return self.pos[sl], self.neg[sl]


def colour_sensor(dn: np.ndarray, bank: NoiseBank, noise: bool = True) -> np.ndarray:
    """Noise-free rgb8 ``dn`` -> recorded rgb8 with sensor noise (saturating)."""
    if not noise:
        return dn
    pos, neg = bank.sample()
    # the crops are strided views of the bank: OpenCV reads them in place (no copies)
    out = cv2.add(dn, pos)
    return cv2.subtract(out, neg, dst=out)


#: COCO keypoint annotation spread per joint, normalised by the object scale (the sigmas
#: of COCO's OKS, cocoapi ``COCOeval.computeOks``): nose, eyes, ears, shoulders, elbows,
#: wrists (0.062), hips, knees, ankles.
COCO_SIGMAS = np.array([0.026, 0.025, 0.025, 0.035, 0.035, 0.079, 0.079, 0.072, 0.072, 0.062,
                        0.062, 0.107, 0.107, 0.087, 0.087, 0.089, 0.089])
assert len(COCO_SIGMAS) == len(COCO17)


@dataclass(frozen=True)
class DetectorModel:
    """What an onboard 2D pose estimator reports (see ``SynthConfig.keypoint_*``).

    Localisation error per axis ``oks_scale * sigma_i * s`` px (COCO's per-joint sigma
    times the object scale ``s``); the smear of a moving joint over the exposure moves the
    reported point along its image velocity and lowers its score.
    """

    oks_scale: float = 1.0
    miss_rate: float = 0.01
    swap_rate: float = 0.004
    latency_ms: float = 20.0
    latency_sd_ms: float = 3.0
    blur_score_px: float = 12.0
    occluded_score: tuple[float, float] = (0.05, 0.3)
    error_corr_s: float = 0.0
    frame_dt_s: float = 1.0 / 30.0

    def rho(self) -> float:
        """Frame-to-frame correlation of the localisation error, ``exp(-dt / tau)``
        (0 = a fresh error every frame)."""
        return float(np.exp(-self.frame_dt_s / self.error_corr_s)) if self.error_corr_s > 0 else 0.0

    def mean_oks(self) -> float:
        """Expected OKS of a visible keypoint: ``1 / (1 + oks_scale^2 / 4)``.

        OKS = exp(-d^2 / (2 s^2 k^2)) with k = 2 sigma (cocoapi) and d^2 = (a sigma s)^2
        chi^2_2, and E[exp(-t chi^2_2)] = 1 / (1 + 2 t) with t = a^2 / 8.
        """
        return 1.0 / (1.0 + self.oks_scale**2 / 4.0)


#: Visibility tolerance per joint (m): the joint centre lies this far inside the surface.
JOINT_TOL = np.array([0.04] * 5 + [0.12, 0.12, 0.09, 0.09, 0.08, 0.08, 0.16, 0.16, 0.11, 0.11,
                                   0.09, 0.09])
assert len(JOINT_TOL) == len(COCO17)


def visibility(Pc: np.ndarray, uv: np.ndarray, zbuf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(in_image, visible) per joint from the z-buffer (occlusion by body, obstacles, border)."""
    H, W = zbuf.shape
    inside = (Pc[:, 2] > 0.1) & (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
    vis = np.zeros(len(Pc), bool)
    if inside.any():
        ui = np.clip(uv[inside, 0].astype(int), 0, W - 1)
        vi = np.clip(uv[inside, 1].astype(int), 0, H - 1)
        vis[inside] = zbuf[vi, ui] >= Pc[inside, 2] - JOINT_TOL[inside]
    return inside, vis


def object_scale(uv: np.ndarray) -> float:
    """COCO object scale ``s`` (px) of a person from its projected joints.

    COCO's ``s^2`` is the segment area; a standing person's silhouette is about half its
    box, the box ~15 % taller than the joints' extent (crown above the eyes, soles below
    the ankles) and at least 0.35 times as wide as tall (the arms by the body).
    """
    h = 1.15 * float(np.ptp(uv[:, 1]))
    w = max(float(np.ptp(uv[:, 0])), 0.35 * h)
    return float(np.sqrt(0.5 * h * w))


def _ar1(state: dict, key: str, fresh: np.ndarray, rho: float) -> np.ndarray:
    """The next standard-normal AR(1) value ``rho prev + sqrt(1 - rho^2) fresh`` (``fresh``
    itself the first time), kept in ``state[key]``."""
    prev = state.get(key)
    x = fresh if prev is None else rho * prev + np.sqrt(1.0 - rho * rho) * fresh
    state[key] = x
    return x


def detect(Pc: np.ndarray, uv: np.ndarray, zbuf: np.ndarray, m: DetectorModel,
           rng: np.random.Generator, quality: float = 1.0, clipped: float = 0.0,
           size: tuple[int, int] = (640, 480), uv_vel: np.ndarray | None = None,
           exposure_s: float = 0.0, state: dict | None = None
           ) -> tuple[np.ndarray, np.ndarray, bool, bool]:
    """Detector output for one person: (uv (17,2), score (17,), detected, swapped).

    Error per axis ``oks_scale * COCO_SIGMAS * s / quality`` px for visible joints, three
    times that for occluded ones (the network guesses); a joint moving at ``uv_vel`` px/s
    is smeared over ``|uv_vel| exposure_s`` px and reported anywhere along the smear
    (uniform, the stamp at mid-exposure) with its score divided by
    ``1 + (smear / blur_score_px)^2``. A joint the z-buffer hides scores uniformly in
    ``occluded_score`` (below the usual 0.3 cut). Border joints are clamped with low score.
    The person is missed with ``miss_rate`` (more when the image is clipped by overexposure)
    or when fewer than 4 joints are visible.

    With ``m.error_corr_s > 0`` and a per-person ``state`` dict kept across frames, the
    standardised error and the place along the smear are AR(1) in time with correlation
    ``m.rho()`` per frame and the same marginals (the place along the smear through the
    normal CDF of an AR(1) latent): a per-frame network sees nearly the same crop in
    consecutive frames and repeats much of its error.
    """
    inside, vis = visibility(Pc, uv, zbuf)
    z = np.maximum(Pc[:, 2], 0.1)
    s = object_scale(uv)
    sig = m.oks_scale * COCO_SIGMAS * s / quality * (1.0 + 2.0 * clipped)
    sig = np.where(vis, sig, 3.0 * sig)
    rho = m.rho() if state is not None else 0.0
    xi = rng.standard_normal((17, 2))
    if rho > 0.0:
        xi = _ar1(state, "xi", xi, rho)  # type: ignore[arg-type]
    e = xi * sig[:, None]
    smear = np.zeros(17)
    if uv_vel is not None and exposure_s > 0:
        d = np.asarray(uv_vel, float) * exposure_s
        smear = np.linalg.norm(d, axis=1)
        if rho > 0.0:
            w = _ar1(state, "w", rng.standard_normal(17), rho)  # type: ignore[arg-type]
            along = ndtr(w) - 0.5  # uniform in (-0.5, 0.5), as the fresh draw
        else:
            along = rng.uniform(-0.5, 0.5, 17)
        e += d * along[:, None]
    out = uv + e
    W, H = size
    out[:, 0] = np.clip(out[:, 0], 0, W - 1)
    out[:, 1] = np.clip(out[:, 1], 0, H - 1)
    base = np.clip(0.95 - 0.015 * z, 0.55, 0.97) * quality * (1.0 - 0.6 * clipped)
    base = base / (1.0 + (smear / m.blur_score_px) ** 2)
    lo, hi = m.occluded_score
    score = np.where(vis, base - 0.05 * rng.random(17),
                     np.where(inside, lo + (hi - lo) * rng.random(17), 0.1 * rng.random(17)))
    p_miss = m.miss_rate + 0.8 * clipped**2 + (0.03 if quality < 0.8 else 0.0)
    detected = bool(vis.sum() >= 4 and rng.random() >= p_miss)
    swapped = bool(rng.random() < m.swap_rate)
    if swapped:
        for a, b in LR_PAIRS:
            out[[a, b]] = out[[b, a]]
            score[[a, b]] = score[[b, a]]
    return out.astype(np.float32), np.clip(score, 0, 1).astype(np.float32), detected, swapped


def latency_ms(m: DetectorModel, rng: np.random.Generator) -> float:
    """Per-frame inference latency (ms), clipped to a plausible range."""
    return float(np.clip(rng.normal(m.latency_ms, m.latency_sd_ms),
                         0.6 * m.latency_ms, 2.5 * m.latency_ms))
