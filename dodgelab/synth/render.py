"""Analytic ray casting of primitives into a z-buffer (vectorised numpy, pure).

Rays are cast through pixel centres in the optical frame with direction
``(x', y', 1)`` (``x' = (u - cx)/fx``), so the ray parameter *is* the depth Z. Each
primitive is intersected only inside its projected bounding box; planes cover the
whole image. Outputs: depth Z (``inf`` where nothing is hit), primitive id and the
camera-frame normal per pixel; :func:`shade` turns them into linear RGB.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NEAR = 0.05


@dataclass
class Prims:
    """Primitives in the camera frame (each list entry carries its integer id)."""

    spheres: list[tuple[np.ndarray, float, int]]
    capsules: list[tuple[np.ndarray, np.ndarray, float, int]]
    boxes: list[tuple[np.ndarray, np.ndarray, np.ndarray, int]]  # centre, half, R_cam_box, id
    planes: list[tuple[np.ndarray, float, int]]  # n.x + d = 0 in the camera frame


class Raster:
    """Pixel rays of a pinhole camera (precomputed once per trial)."""

    def __init__(self, width: int, height: int, fx: float, fy: float, cx: float, cy: float):
        self.w, self.h = int(width), int(height)
        self.fx, self.fy, self.cx, self.cy = fx, fy, cx, cy
        u = (np.arange(self.w, dtype=np.float32) + 0.0 - cx) / fx
        v = (np.arange(self.h, dtype=np.float32) + 0.0 - cy) / fy
        self.xr = np.broadcast_to(u[None, :], (self.h, self.w))
        self.yr = np.broadcast_to(v[:, None], (self.h, self.w))
        self.D = np.stack([self.xr, self.yr, np.ones((self.h, self.w), np.float32)], -1)
        self.D2 = np.sum(self.D * self.D, -1)

    def project(self, P: np.ndarray) -> np.ndarray:
        """Camera-frame points (..., 3) -> pixel coordinates (..., 2)."""
        z = P[..., 2]
        return np.stack([self.fx * P[..., 0] / z + self.cx, self.fy * P[..., 1] / z + self.cy], -1)

    def bbox(self, lo: np.ndarray, hi: np.ndarray) -> tuple[int, int, int, int] | None:
        """Pixel box (v0, v1, u0, u1) of the camera-frame AABB [lo, hi]; None if not visible."""
        if hi[2] <= NEAR:
            return None
        if lo[2] <= NEAR:
            return 0, self.h, 0, self.w
        xs = np.array([lo[0], hi[0]])
        ys = np.array([lo[1], hi[1]])
        zs = np.array([lo[2], hi[2]])
        us = self.fx * xs[:, None] / zs[None, :] + self.cx
        vs = self.fy * ys[:, None] / zs[None, :] + self.cy
        u0, u1 = int(np.floor(us.min())), int(np.ceil(us.max())) + 1
        v0, v1 = int(np.floor(vs.min())), int(np.ceil(vs.max())) + 1
        u0, u1 = max(u0, 0), min(u1, self.w)
        v0, v1 = max(v0, 0), min(v1, self.h)
        if u0 >= u1 or v0 >= v1:
            return None
        return v0, v1, u0, u1


def _update(zb: np.ndarray, ib: np.ndarray, nb: np.ndarray, sl: tuple[slice, slice],
            t: np.ndarray, n: np.ndarray, pid: int) -> None:
    zs = zb[sl]
    m = t < zs
    if not m.any():
        return
    zs[m] = t[m]
    ib[sl][m] = pid
    nb[sl][m] = n[m]


def render(r: Raster, prims: Prims) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Depth Z (H,W) float32 (``inf`` = no hit), ids (H,W) int16 (-1), normals (H,W,3)."""
    H, W = r.h, r.w
    nb = np.empty((H, W, 3), np.float32)  # only meaningful where an object was hit
    D = r.D
    u = np.arange(W, dtype=np.float32)
    v = np.arange(H, dtype=np.float32)
    zb = np.full((H, W), np.inf, np.float32)
    ib = np.full((H, W), -1, np.int16)
    for n, d, pid in prims.planes:
        # a plane's inverse depth is affine in the pixel: 1/Z = -(n . (x', y', 1)) / d
        if abs(d) < 1e-9:
            continue
        au = ((-n[0] / (r.fx * d)) * (u - r.cx) - n[2] / d).astype(np.float32)
        av = ((-n[1] / (r.fy * d)) * (v - r.cy)).astype(np.float32)
        inv = av[:, None] + au[None, :]
        inv = np.maximum(inv, np.float32(1e-4))  # behind the camera / horizon -> 10 km
        t = np.reciprocal(inv)
        m = t < zb
        np.copyto(zb, t, where=m)
        ib[m] = pid
    zb[zb > 1e3] = np.inf
    for c, rad, pid in prims.spheres:
        bb = r.bbox(c - rad, c + rad)
        if bb is None:
            continue
        sl = (slice(bb[0], bb[1]), slice(bb[2], bb[3]))
        Ds = D[sl]
        a = r.D2[sl]
        b = Ds @ c.astype(np.float32)
        cc = float(c @ c - rad * rad)
        h = b * b - a * cc
        hit = h >= 0
        t = np.full(a.shape, np.inf, np.float32)
        t[hit] = (b[hit] - np.sqrt(h[hit])) / a[hit]
        t[t <= NEAR] = np.inf
        with np.errstate(invalid="ignore"):
            nrm = (Ds * t[..., None] - c) / rad
        _update(zb, ib, nb, sl, t, nrm.astype(np.float32), pid)
    for pa, pb, rad, pid in prims.capsules:
        lo = np.minimum(pa, pb) - rad
        hi = np.maximum(pa, pb) + rad
        bb = r.bbox(lo, hi)
        if bb is None:
            continue
        sl = (slice(bb[0], bb[1]), slice(bb[2], bb[3]))
        t, nrm = _capsule(D[sl], r.D2[sl], pa, pb, rad)
        _update(zb, ib, nb, sl, t, nrm, pid)
    for c, half, Rb, pid in prims.boxes:
        corners = c + (np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T * half) @ Rb.T  # noqa: E501
        bb = r.bbox(corners.min(0), corners.max(0))
        if bb is None:
            continue
        sl = (slice(bb[0], bb[1]), slice(bb[2], bb[3]))
        t, nrm = _box(D[sl], c, half, Rb)
        _update(zb, ib, nb, sl, t, nrm, pid)
    return zb, ib, nb


def _capsule(D: np.ndarray, D2: np.ndarray, pa: np.ndarray, pb: np.ndarray,
             rad: float) -> tuple[np.ndarray, np.ndarray]:
    ba = (pb - pa).astype(np.float32)
    oa = (-pa).astype(np.float32)
    baba = float(ba @ ba)
    bard = D @ ba
    baoa = float(ba @ oa)
    rdoa = D @ oa
    oaoa = float(oa @ oa)
    a = baba * D2 - bard * bard
    b = baba * rdoa - baoa * bard
    c = baba * oaoa - baoa * baoa - rad * rad * baba
    h = b * b - a * c
    t = np.full(D2.shape, np.inf, np.float32)
    hit = h >= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        tb = (-b - np.sqrt(np.where(hit, h, 0))) / a
        y = baoa + tb * bard
        body = hit & (y > 0) & (y < baba) & (a > 1e-12)
        t[body] = tb[body]
        # caps: the sphere on the side where the cylinder hit fell outside
        cap_hit = hit & ~body
        out_n = np.zeros((*D2.shape, 3), np.float32)
        for end, sel in ((pa, cap_hit & (y <= 0)), (pb, cap_hit & (y >= baba))):
            if not sel.any():
                continue
            e = end.astype(np.float32)
            bs = D[sel] @ e
            cs = float(e @ e - rad * rad)
            hs = bs * bs - D2[sel] * cs
            ok = hs >= 0
            ts = np.full(bs.shape, np.inf, np.float32)
            ts[ok] = (bs[ok] - np.sqrt(hs[ok])) / D2[sel][ok]
            t[sel] = ts
        t[t <= NEAR] = np.inf
        P = D * t[..., None]
        # normal: from the closest axis point
        s = np.clip(((P + oa) @ ba) / baba, 0.0, 1.0)
        axis = pa.astype(np.float32) + s[..., None] * ba
        out_n = (P - axis) / rad
    return t, out_n.astype(np.float32)


def _box(D: np.ndarray, c: np.ndarray, half: np.ndarray,
         Rb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    Rb32 = Rb.astype(np.float32)
    o = (-c @ Rb).astype(np.float32)  # ray origin in the box frame
    d = D @ Rb32  # directions in the box frame
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (-half.astype(np.float32) - o) * inv
        t2 = (half.astype(np.float32) - o) * inv
    tmin3 = np.minimum(t1, t2)
    tmax3 = np.maximum(t1, t2)
    tmin = np.nanmax(tmin3, -1)
    tmax = np.nanmin(tmax3, -1)
    hit = (tmax >= tmin) & (tmax > NEAR)
    t = np.where(hit, np.where(tmin > NEAR, tmin, np.inf), np.inf).astype(np.float32)
    ax = np.argmax(np.nan_to_num(tmin3, nan=-np.inf), -1)
    sgn = -np.sign(np.take_along_axis(d, ax[..., None], -1)[..., 0])
    nl = np.zeros(d.shape, np.float32)
    np.put_along_axis(nl, ax[..., None], sgn[..., None].astype(np.float32), -1)
    return t, nl @ Rb32.T


def shade(albedo: np.ndarray, normals: np.ndarray, l_cam: np.ndarray, ambient: float,
          sun: float) -> np.ndarray:
    """Lambertian intensity: ``albedo * (ambient + sun * max(0, n.l))`` (H,W,3) float32."""
    ndl = np.maximum(normals @ l_cam.astype(np.float32), 0.0)
    return albedo * (ambient + sun * ndl)[..., None]
