"""Analytic ray casting of primitives into a z-buffer (vectorised numpy, pure).

Rays are cast through pixel centres in the optical frame with direction
``(x', y', 1)`` (``x' = (u - cx)/fx``), so the ray parameter *is* the depth Z. Each
primitive is intersected only inside its projected bounding box; planes cover the
whole image. Outputs: depth Z (``inf`` where nothing is hit), primitive id and the
camera-frame normal per pixel; :func:`shade` turns them into linear RGB.

Speed (synth is ~1,000 trials x 90 frames): inside a box the ray directions are the
outer "sum" of a column vector ``x'`` and a row vector ``y'``, so every ray-primitive
term is a broadcast of two 1-D vectors (no (h, w, 3) direction gathers or matmuls);
the intersection itself is float32 (depth error ~1e-7 relative, far below the 1 mm
quantisation). Normals are computed only for the pixels that win the z-test, not for
the whole box.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

NEAR = 0.05
F32 = np.float32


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
        self.xu, self.yv = u, v  # x', y' per column / row (float32)
        self.xr = np.broadcast_to(u[None, :], (self.h, self.w))
        self.yr = np.broadcast_to(v[:, None], (self.h, self.w))
        self.D = np.stack([self.xr, self.yr, np.ones((self.h, self.w), np.float32)], -1)
        self.D2 = np.sum(self.D * self.D, -1)
        # plane pass scratch (reused across frames: planes are full-image)
        self._buf = np.empty((self.h, self.w), np.float32)
        self._m = np.empty((self.h, self.w), bool)
        self._uf = np.arange(self.w, dtype=np.float32) - np.float32(cx)
        self._vf = np.arange(self.h, dtype=np.float32) - np.float32(cy)

    def project(self, P: np.ndarray) -> np.ndarray:
        """Camera-frame points (..., 3) -> pixel coordinates (..., 2)."""
        z = P[..., 2]
        return np.stack([self.fx * P[..., 0] / z + self.cx, self.fy * P[..., 1] / z + self.cy], -1)

    def bbox(self, lo: np.ndarray, hi: np.ndarray) -> tuple[int, int, int, int] | None:
        """Pixel box (v0, v1, u0, u1) of the camera-frame AABB [lo, hi]; None if not visible."""
        # plain floats: this runs ~20 times a frame on 2-vectors, where numpy's per-call
        # overhead dominates
        lx, ly, lz = float(lo[0]), float(lo[1]), float(lo[2])
        hx, hy, hz = float(hi[0]), float(hi[1]), float(hi[2])
        if hz <= NEAR:
            return None
        if lz <= NEAR:
            return 0, self.h, 0, self.w
        # x/z over z in [lz, hz] is extreme at an end: min over {lx, hx} x {1/lz, 1/hz}
        il, ih = 1.0 / lz, 1.0 / hz
        xs = (lx * il, lx * ih, hx * il, hx * ih)
        ys = (ly * il, ly * ih, hy * il, hy * ih)
        u0 = math.floor(self.fx * min(xs) + self.cx)
        u1 = math.ceil(self.fx * max(xs) + self.cx) + 1
        v0 = math.floor(self.fy * min(ys) + self.cy)
        v1 = math.ceil(self.fy * max(ys) + self.cy) + 1
        u0, u1 = max(u0, 0), min(u1, self.w)
        v0, v1 = max(v0, 0), min(v1, self.h)
        if u0 >= u1 or v0 >= v1:
            return None
        return v0, v1, u0, u1


def _commit(r: Raster, zb: np.ndarray, ib: np.ndarray, nb: np.ndarray,
            bb: tuple[int, int, int, int], t: np.ndarray, pid: int):
    """z-test ``t`` (box ``bb``) into the buffers; return the winners' camera points (n, 3)
    and their flat pixel indices, or None if nothing won."""
    v0, v1, u0, u1 = bb
    zs = zb[v0:v1, u0:u1]
    m = t < zs
    rr, cc = np.nonzero(m)
    if not len(rr):
        return None
    np.copyto(zs, t, where=m)
    np.copyto(ib[v0:v1, u0:u1], pid, where=m)
    tm = t[rr, cc]
    rr += v0
    cc += u0
    P = np.empty((len(tm), 3), np.float32)
    np.multiply(r.xu[cc], tm, out=P[:, 0])
    np.multiply(r.yv[rr], tm, out=P[:, 1])
    P[:, 2] = tm
    return P, rr, cc


@dataclass
class _Rays:
    """The pixel rays inside several pixel boxes, concatenated (box ``k``'s rays row-major).

    Every sphere (or capsule) of a frame is cast in one pass over these flat arrays,
    not one small box at a time: ~20 primitives of ~1,000 pixels each made the per-call
    numpy overhead the cost. The arithmetic per ray is unchanged, so depths are too.
    """

    x: np.ndarray  # x' per ray (float32)
    y: np.ndarray  # y' per ray
    D2: np.ndarray  # |(x', y', 1)|^2 per ray
    k: np.ndarray  # box index per ray
    bounds: list[tuple[int, int, int, int]]  # (start, end, h, w) per box

    @classmethod
    def gather(cls, r: Raster, bbs: list[tuple[int, int, int, int]]) -> _Rays:
        xs, ys, ds, bounds, n = [], [], [], [], 0
        for v0, v1, u0, u1 in bbs:
            h, w = v1 - v0, u1 - u0
            xs.append(r.xr[v0:v1, u0:u1].ravel())
            ys.append(r.yr[v0:v1, u0:u1].ravel())
            ds.append(r.D2[v0:v1, u0:u1].ravel())
            bounds.append((n, n + h * w, h, w))
            n += h * w
        k = np.repeat(np.arange(len(bbs)), [b[1] - b[0] for b in bounds])
        return cls(np.concatenate(xs), np.concatenate(ys), np.concatenate(ds), k, bounds)

    def blocks(self, t: np.ndarray) -> list[np.ndarray]:
        """``t`` (one value per ray) as one (h, w) view per box."""
        return [t[a:b].reshape(h, w) for a, b, h, w in self.bounds]


def _sphere_coefs(c: list[np.ndarray], rad: list[float]) -> np.ndarray:
    """(4, K) float32 per sphere: centre x, y, z and ``|c|^2 - rad^2``."""
    return np.array([[float(ci[0]), float(ci[1]), float(ci[2]), float(ci @ ci) - ri * ri]
                     for ci, ri in zip(c, rad, strict=True)], np.float64).T.astype(np.float32)


def _sphere_t(x: np.ndarray, y: np.ndarray, D2: np.ndarray, co: np.ndarray) -> np.ndarray:
    """Nearest hit Z of rays ``(x, y, 1)`` with spheres ``co`` ((4, n) from
    :func:`_sphere_coefs`, one per ray); nan/<=NEAR where none."""
    b = x * co[0] + y * co[1]
    b += co[2]
    h = b * b
    h -= D2 * co[3]
    np.sqrt(h, out=h)  # nan where the ray misses
    b -= h
    b /= D2
    return b


def render(r: Raster, prims: Prims) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Depth Z (H,W) float32 (``inf`` = no hit), ids (H,W) int16 (-1), normals (H,W,3)."""
    H, W = r.h, r.w
    nb = np.empty((H, W, 3), np.float32)  # only meaningful where an object was hit
    zb = np.full((H, W), np.inf, np.float32)
    ib = np.full((H, W), -1, np.int16)
    buf, m = r._buf, r._m
    first = True
    for n, d, pid in prims.planes:
        # a plane's inverse depth is affine in the pixel: 1/Z = -(n . (x', y', 1)) / d
        if abs(d) < 1e-9:
            continue
        au = ((-n[0] / (r.fx * d)) * r._uf - n[2] / d).astype(np.float32)
        av = ((-n[1] / (r.fy * d)) * r._vf).astype(np.float32)
        np.add(av[:, None], au[None, :], out=buf)
        # (cv2's max/divide/masked copy are 3-4x faster than numpy's here: no NaN
        # bookkeeping; all values are finite and positive after the clamp)
        cv2.max(buf, 1e-4, dst=buf)  # behind the camera / horizon -> 10 km
        cv2.divide(1.0, buf, dst=buf)
        if first:  # every pixel beats inf: no test needed
            zb[...] = buf
            ib[...] = pid
            first = False
            continue
        np.less(buf, zb, out=m)
        mu = m.view(np.uint8)
        cv2.copyTo(buf, mu, zb)
        np.copyto(ib, pid, where=m)
    np.greater(zb, np.float32(1e3), out=m)
    np.copyto(zb, np.inf, where=m)
    inf = np.float32(np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        sph = [(c, rad, pid, bb) for c, rad, pid in prims.spheres
               if (bb := r.bbox(c - rad, c + rad)) is not None]
        if sph:
            rays = _Rays.gather(r, [s[3] for s in sph])
            co = _sphere_coefs([s[0] for s in sph], [s[1] for s in sph])
            t_all = _sphere_t(rays.x, rays.y, rays.D2, co[:, rays.k])
            t_all[~(t_all > NEAR)] = inf  # misses (nan) and hits behind the near plane
            for (c, rad, pid, bb), t in zip(sph, rays.blocks(t_all), strict=True):
                won = _commit(r, zb, ib, nb, bb, t, pid)
                if won is not None:
                    P, rr, cc = won
                    nb[rr, cc] = (P - c.astype(np.float32)) * np.float32(1.0 / rad)
        caps = [(pa, pb, rad, pid, bb) for pa, pb, rad, pid in prims.capsules
                if (bb := r.bbox(np.minimum(pa, pb) - rad, np.maximum(pa, pb) + rad))
                is not None]
        if caps:
            rays = _Rays.gather(r, [c[4] for c in caps])
            t_all = _capsule_t(rays, caps)
            for (pa, pb, rad, pid, bb), t in zip(caps, rays.blocks(t_all), strict=True):
                won = _commit(r, zb, ib, nb, bb, t, pid)
                if won is not None:
                    P, rr, cc = won
                    # normal: from the closest axis point
                    ba = (pb - pa).astype(np.float32)
                    pa32 = pa.astype(np.float32)
                    s = np.clip(((P - pa32) @ ba) / np.float32(ba @ ba), 0.0, 1.0)
                    nb[rr, cc] = (P - pa32 - s[:, None] * ba) * np.float32(1.0 / rad)
        for c, half, Rb, pid in prims.boxes:
            corners = c + (np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T * half) @ Rb.T  # noqa: E501
            bb = r.bbox(corners.min(0), corners.max(0))
            if bb is None:
                continue
            v0, v1, u0, u1 = bb
            t = _box_t(r.xu[None, u0:u1], r.yv[v0:v1, None], c, half, Rb)
            won = _commit(r, zb, ib, nb, bb, t, pid)
            if won is not None:
                P, rr, cc = won
                # the face hit is the box axis where the point sits at its half size
                q = (P - c.astype(np.float32)) @ Rb.astype(np.float32)
                ax = np.argmax(np.abs(q) / half.astype(np.float32), -1)
                nl = np.zeros(q.shape, np.float32)
                k = np.arange(len(q))
                nl[k, ax] = np.sign(q[k, ax])
                nb[rr, cc] = nl @ Rb.astype(np.float32).T
    return zb, ib, nb


def _capsule_t(rays: _Rays, caps: list[tuple[np.ndarray, np.ndarray, float, int, tuple]]
               ) -> np.ndarray:
    """Nearest hit Z of each ray with its capsule ``caps[rays.k]`` (a, b, radius, ...); inf if none.

    Infinite cylinder first (iq's capsule intersection); where its hit lies beyond an
    end of the segment, the sphere of that end.
    """
    co = []
    for pa, pb, rad, *_ in caps:  # per capsule: ba, oa, |ba|^2, ba.oa, the quadratic's c
        ba = (pb - pa).astype(np.float32)
        oa = (-pa).astype(np.float32)
        baba = float(ba @ ba)
        baoa = float(ba @ oa)
        oaoa = float(oa @ oa)
        co.append((*ba.tolist(), *oa.tolist(), baba, baoa,
                   float(F32(baba * oaoa - baoa * baoa - rad * rad * baba))))
    ba0, ba1, ba2, oa0, oa1, oa2, baba, baoa, c = np.array(co, np.float32).T[:, rays.k]
    x, y, D2 = rays.x, rays.y, rays.D2
    bard = x * ba0 + y * ba1
    bard += ba2
    rdoa = x * oa0 + y * oa1
    rdoa += oa2
    a = baba * D2 - bard * bard
    b = baba * rdoa
    b -= baoa * bard
    h = b * b
    h -= a * c
    np.sqrt(h, out=h)  # nan where the infinite cylinder is missed (then so is the capsule)
    tb = -b
    tb -= h
    tb /= a
    yy = bard * tb
    yy += baoa
    body = (yy > 0) & (yy < baba) & (a > 1e-12)
    hit = ~np.isnan(h)
    t = np.where(body, tb, np.float32(np.inf))
    capa = hit & ~body & (yy <= 0)
    capb = hit & ~body & (yy >= baba)
    for cap, end in ((capa, 0), (capb, 1)):  # b's cap last: it wins where both apply
        i = np.flatnonzero(cap)
        if len(i):
            co_end = _sphere_coefs([cp[end] for cp in caps], [cp[2] for cp in caps])
            t[i] = _sphere_t(x[i], y[i], D2[i], co_end[:, rays.k[i]])
    t[~(t > NEAR)] = np.inf  # nan (cap missed) and behind the near plane
    return t


def _box_t(x: np.ndarray, y: np.ndarray, c: np.ndarray, half: np.ndarray,
           Rb: np.ndarray) -> np.ndarray:
    """Nearest hit Z of rays ``(x, y, 1)`` with an oriented box (slab test); inf if none."""
    o = (-c @ Rb).astype(np.float32)  # ray origin in the box frame
    Rb32 = Rb.astype(np.float32)
    hf = half.astype(np.float32)
    tmin = tmax = None
    for k in range(3):
        dk = x * Rb32[0, k] + y * Rb32[1, k]
        dk += Rb32[2, k]
        inv = np.reciprocal(dk, out=dk)
        t1 = (-hf[k] - o[k]) * inv
        t2 = (hf[k] - o[k]) * inv
        lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
        # fmax/fmin skip the nan of 0 * inf (a ray in the slab's plane), like nanmax
        tmin = lo if tmin is None else np.fmax(tmin, lo)
        tmax = hi if tmax is None else np.fmin(tmax, hi)
    hit = (tmax >= tmin) & (tmax > NEAR) & (tmin > NEAR)
    return np.where(hit, tmin, np.float32(np.inf)).astype(np.float32, copy=False)


def shade(albedo: np.ndarray, normals: np.ndarray, l_cam: np.ndarray, ambient: float,
          sun: float) -> np.ndarray:
    """Lambertian intensity: ``albedo * (ambient + sun * max(0, n.l))`` (H,W,3) float32."""
    ndl = np.maximum(normals @ l_cam.astype(np.float32), 0.0)
    return albedo * (ambient + sun * ndl)[..., None]
