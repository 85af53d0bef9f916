"""Turn a :class:`~dodgelab.synth.world.TrialPlan` into primitives and images per frame."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from dodgelab.synth.render import Prims, Raster, render
from dodgelab.synth.world import TrialPlan
from dodgelab.types import JOINT_INDEX as J

# (name, point a, point b or None for a sphere, radius key, colour key)
BODY_PRIMS: tuple[tuple[str, str, str | None, str, str], ...] = (
    ("head", "head", None, "head", "skin"),
    ("neck", "neck", "head", "neck", "skin"),
    ("torso_c", "pelvis", "neck", "torso_c", "shirt"),
    ("torso_l", "j:left_hip", "j:left_shoulder", "torso", "shirt"),
    ("torso_r", "j:right_hip", "j:right_shoulder", "torso", "shirt"),
    ("shoulders", "j:left_shoulder", "j:right_shoulder", "shoulder_bar", "shirt"),
    ("pelvis", "j:left_hip", "j:right_hip", "pelvis_bar", "pants"),
    ("upper_arm_l", "j:left_shoulder", "j:left_elbow", "upper_arm", "shirt"),
    ("upper_arm_r", "j:right_shoulder", "j:right_elbow", "upper_arm", "shirt"),
    ("forearm_l", "j:left_elbow", "j:left_wrist", "forearm", "skin"),
    ("forearm_r", "j:right_elbow", "j:right_wrist", "forearm", "skin"),
    ("hand_l", "hand_left", None, "hand", "skin"),
    ("hand_r", "hand_right", None, "hand", "skin"),
    ("thigh_l", "j:left_hip", "j:left_knee", "thigh", "pants"),
    ("thigh_r", "j:right_hip", "j:right_knee", "thigh", "pants"),
    ("shank_l", "j:left_knee", "j:left_ankle", "shank", "pants"),
    ("shank_r", "j:right_knee", "j:right_ankle", "shank", "pants"),
    ("foot_l", "j:left_ankle", "toe_left", "foot", "shoes"),
    ("foot_r", "j:right_ankle", "toe_right", "foot", "shoes"),
)


@dataclass
class FrameGeometry:
    """One rendered frame: true depth, ids, normals and the camera pose."""

    t: float
    T_world_cam: np.ndarray
    z: np.ndarray
    ids: np.ndarray
    normals: np.ndarray
    joints_world: list[np.ndarray]  # per actor (17, 3)
    ball_world: list[np.ndarray]  # per flight (3,)
    n_planes: int = 0  # ids below this are planes
    covered: bool = False  # a plane was cast: every pixel has an id (none is -1)
    _obj: np.ndarray | None = None

    @property
    def obj_idx(self) -> np.ndarray:
        """Flat indices of the pixels showing an object (not a plane), computed once."""
        if self._obj is None:
            self._obj = np.flatnonzero(self.ids.reshape(-1) >= self.n_planes)
        return self._obj


class SceneRenderer:
    """Renders the plan's world at any time (ids: floor 0, wall 1, boxes, bodies, balls)."""

    def __init__(self, plan: TrialPlan):
        c = plan.cfg
        self.plan = plan
        self.raster = Raster(c.width, c.height, c.fx, c.fy, c.cx, c.cy)
        lut: list[tuple[float, float, float]] = [w[2] for w in plan.walls]
        self.n_walls = len(lut)
        self.box_ids = []
        for b in plan.boxes:
            self.box_ids.append(len(lut))
            lut.append(b.color)
        self.actor_base = []
        for a in plan.actors:
            self.actor_base.append(len(lut))
            cols = dict(a.colors)
            cols.setdefault("shoes", (0.08, 0.08, 0.09))
            for _, _, _, _, ck in BODY_PRIMS:
                lut.append(tuple(cols.get(ck, (0.5, 0.5, 0.5))))
        self.ball_ids = []
        for f in plan.flights:
            self.ball_ids.append(len(lut))
            lut.append(f.projectile.color)
        self.lut = np.array(lut, np.float32)
        lum = self.lut @ np.array([0.3, 0.6, 0.1], np.float32)
        self.dark_lut = lum < 0.12
        self.dark_lut[self.ball_ids] = True  # small/thin, fast: stereo often fails on it
        self.radii = [a.radii() for a in plan.actors]
        self._pre: dict[float, tuple[np.ndarray, list[dict[str, np.ndarray]]]] = {}
        self._bases: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def precompute(self, times: np.ndarray) -> None:
        """Evaluate camera poses and every actor's skeleton at all ``times`` in one batch.

        The kinematics are vectorised over time, so one call for a trial's 90 frames
        costs about what one frame did; :meth:`geometry` then looks its time up here.
        """
        times = np.asarray(times, float)
        if not len(times):
            return
        p, R = self.plan.uav_pose(times)
        from dodgelab.synth.world import T_UAV_CAM
        pts = [a.points(times) for a in self.plan.actors]
        for i, t in enumerate(times):
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R[i], p[i]
            self._pre[float(t)] = (T @ T_UAV_CAM,
                                   [{k: v[i:i + 1] for k, v in pa.items()} for pa in pts])

    def dark_mask(self, g: FrameGeometry) -> np.ndarray:
        """Pixels on dark / thin surfaces (stereo dropouts), from the ids of frame ``g``."""
        ids = g.ids
        dark = np.zeros(ids.shape, bool)
        for i in range(g.n_planes):
            if self.dark_lut[i]:
                dark |= ids == i
        idx = g.obj_idx
        if len(idx):
            sel = idx[self.dark_lut[ids.reshape(-1)[idx]]]
            dark.reshape(-1)[sel] = True
        if not g.covered:
            dark &= ids >= 0
        return dark

    def geometry(self, t: float) -> FrameGeometry:
        """Cast the scene at trial time ``t``."""
        plan = self.plan
        pre = self._pre.get(float(t))
        T = pre[0] if pre is not None else plan.T_world_cam(t)
        Rwc, o = T[:3, :3], T[:3, 3]
        Rcw = Rwc.T

        def cam(p: np.ndarray) -> np.ndarray:
            return (p - o) @ Rwc

        planes = [(Rcw @ n, float(d + n @ o), i) for i, (n, d, _) in enumerate(plan.walls)]
        spheres: list = []
        capsules: list = []
        joints_w = []
        tt = np.array([t])
        apts = pre[1] if pre is not None else [a.points(tt) for a in plan.actors]
        for ai in range(len(plan.actors)):
            pts = {k: v[0] for k, v in apts[ai].items()}
            joints_w.append(pts["joints"])
            rad = self.radii[ai]
            for k, (_, pa, pb, rk, _) in enumerate(BODY_PRIMS):
                pid = self.actor_base[ai] + k
                A = pts["joints"][J[pa[2:]]] if pa.startswith("j:") else pts[pa]
                if pb is None:
                    spheres.append((cam(A), rad[rk], pid))
                else:
                    B = pts["joints"][J[pb[2:]]] if pb.startswith("j:") else pts[pb]
                    capsules.append((cam(A), cam(B), rad[rk], pid))
        balls = []
        for fi, f in enumerate(plan.flights):
            a = plan.actors[f.actor]
            hand = apts[f.actor][f"hand_{a.hand}"]
            p, _, _ = f.state(tt, hand_pos=hand)
            balls.append(p[0])
            spheres.append((cam(p[0]), f.projectile.radius_m, self.ball_ids[fi]))
        boxes = []
        for bi, b in enumerate(plan.boxes):
            c, s = np.cos(b.yaw), np.sin(b.yaw)
            Rb = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
            boxes.append((cam(b.center), b.half, Rcw @ Rb, self.box_ids[bi]))
        z, ids, nrm = render(self.raster, Prims(spheres, capsules, boxes, planes))
        covered = any(abs(d) >= 1e-9 for _, d, _ in planes)  # render casts these everywhere
        return FrameGeometry(t, T, z, ids, nrm, joints_w, balls, self.n_walls, covered)

    # -- colour ----------------------------------------------------------------
    TEX_PX_PER_M = 40.0
    TEX_TILES = 4

    def _textures(self) -> None:
        """Periodic plane textures (albedo, float32 and lit uint8 DN) in plane coordinates."""
        plan = self.plan
        L = plan.lighting
        rng = np.random.default_rng(plan.seeds[5])
        s = self.TEX_PX_PER_M
        self.tex = []
        for i, (n, _, alb) in enumerate(plan.walls):
            size = int(2.4 * s)
            a = (np.arange(size) + 0.5) / s
            A, B = np.meshgrid(a, a)  # plane coords (e_a along columns, e_b along rows)
            if i == 0:  # floor: 0.5 m tiles with grain
                pat = 0.78 + 0.22 * ((np.floor(A / 0.5) + np.floor(B / 0.5)) % 2)
            else:  # wall: 0.4 m bands and 1.2 m panels
                pat = 0.82 + 0.1 * (np.floor(B / 0.4) % 2) + 0.08 * (np.floor(A / 1.2) % 2)
            pat = pat * (1.0 + 0.04 * rng.standard_normal(pat.shape))
            lin = (np.asarray(alb)[None, None, :] * pat[..., None]).astype(np.float32)
            shade_k = L.ambient + L.sun * max(float(n @ L.sun_dir), 0.0)
            dn = 255.0 * np.sqrt(np.clip(lin * shade_k * L.exposure, 0, 1))
            dn = np.clip(dn + 0.5, 0, 255).astype(np.uint8)
            # 4 x 4 copies of the period: the warp wraps coordinates modulo the texture
            # size, so a multiple of the period samples the same texels, and more of them
            # fall inside the image (OpenCV's out-of-range wrap path is ~2x slower)
            k = self.TEX_TILES
            self.tex.append((np.tile(lin, (k, k, 1)), np.tile(dn, (k, k, 1))))

    def _plane_basis(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Texture axes (e_a, e_b) and origin of plane ``i`` (computed once per plane)."""
        if i not in self._bases:
            self._bases[i] = self._compute_plane_basis(i)
        return self._bases[i]

    def _compute_plane_basis(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n, d, _ = self.plan.walls[i]
        ref = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
        ea = ref - (ref @ n) * n
        ea /= np.linalg.norm(ea)
        eb = np.cross(n, ea)
        if i > 0:  # walls: rows go down in z
            eb = -np.array([0, 0, 1.0]) if abs(n[2]) < 0.9 else eb
            ea = np.cross(eb, n)
        P0 = -d * n
        return ea, eb, P0

    def _warp(self, i: int, T: np.ndarray, img: np.ndarray, span: tuple[int, int] | None = None,
              dst: np.ndarray | None = None) -> np.ndarray:
        """Texture of plane ``i`` as seen by the camera at pose ``T`` (homography warp).

        ``span = (r0, r1)`` warps only image rows r0..r1-1 (into ``dst`` if given).
        """
        n, d, _ = self.plan.walls[i]
        ea, eb, P0 = self._plane_basis(i)
        R, o = T[:3, :3], T[:3, 3]
        r = self.raster
        Kinv = np.array([[1 / r.fx, 0, -r.cx / r.fx], [0, 1 / r.fy, -r.cy / r.fy], [0, 0, 1.0]])
        no = float(n @ o + d)
        rows = np.stack([(ea @ (o - P0)) * n - no * ea, (eb @ (o - P0)) * n - no * eb, n])
        Hm = rows @ R @ Kinv
        s = self.TEX_PX_PER_M
        S = np.array([[s, 0, -0.5], [0, s, -0.5], [0, 0, 1.0]])
        M = S @ Hm
        r0, r1 = span if span is not None else (0, r.h)
        if r0:
            M = M @ np.array([[1.0, 0, 0], [0, 1.0, r0], [0, 0, 1.0]])  # dst row y -> y + r0
        kw = {} if dst is None else {"dst": dst}
        return cv2.warpPerspective(img, M, (r.w, r1 - r0), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,  # noqa: E501
                                   borderMode=cv2.BORDER_WRAP, **kw)

    def colour(self, g: FrameGeometry) -> np.ndarray:
        """Noise-free rgb8 DN image: textured planes and Lambert-shaded bodies, exposure, gamma."""
        if not hasattr(self, "tex"):
            self._textures()
        plan = self.plan
        L = plan.lighting
        Rwc, o = g.T_world_cam[:3, :3], g.T_world_cam[:3, 3]
        ids = g.ids
        spot = L.spot_pos is not None and L.spot_power > 0
        D = self.raster.D
        H, W = ids.shape
        if spot:
            Lc = ((L.spot_pos - o) @ Rwc).astype(np.float32)
            # the spot on the planes varies smoothly: evaluate it on a 1/8 grid
            zs = cv2.resize(np.where(np.isfinite(g.z), g.z, 0).astype(np.float32), (W // 8, H // 8),
                            interpolation=cv2.INTER_NEAREST)
            Ds = cv2.resize(D, (W // 8, H // 8), interpolation=cv2.INTER_NEAREST)
            ids_s = cv2.resize(ids, (W // 8, H // 8), interpolation=cv2.INTER_NEAREST)
            ns = np.zeros((*ids_s.shape, 3), np.float32)
            for i, (n, _, _) in enumerate(plan.walls):
                ns[ids_s == i] = Rwc.T @ n
            v = Lc - Ds * zs[..., None]
            d2 = np.sum(v * v, -1)
            sp = L.spot_power * np.maximum(np.sum(ns * v, -1) / np.sqrt(d2 + 1e-6), 0) / (d2 + 0.3)
            sp = cv2.resize(sp.astype(np.float32), (W, H), interpolation=cv2.INTER_LINEAR)
            img = np.zeros((H, W, 3), np.float32)
            for i, (n, _, _) in enumerate(plan.walls):
                lin = self._warp(i, g.T_world_cam, self.tex[i][0])
                k = L.ambient + L.sun * max(float(n @ L.sun_dir), 0.0)
                m = ids == i
                img[m] = lin[m] * (k + sp[m])[:, None]
            out = np.clip(255.0 * np.sqrt(np.clip(img * L.exposure, 0, 1)) + 0.5, 0, 255)
            out = out.astype(np.uint8)
        else:
            # each plane's texture is warped only over the rows where it is visible (the
            # floor and the back wall split the image at the horizon, so about half each)
            out = np.zeros((H, W, 3), np.uint8)
            for i in range(len(plan.walls)):
                m = ids == i
                rows = np.flatnonzero(m.any(1))
                if not len(rows):
                    continue
                r0, r1 = int(rows[0]), int(rows[-1]) + 1
                if i == 0:
                    self._warp(0, g.T_world_cam, self.tex[0][1], (r0, r1), out[r0:r1])
                else:
                    wimg = self._warp(i, g.T_world_cam, self.tex[i][1], (r0, r1))
                    # cv2's masked copy: ~100x faster than np.copyto with a broadcast mask
                    cv2.copyTo(wimg, m[r0:r1].view(np.uint8), out[r0:r1])
        # objects: shade only their pixels
        idx = g.obj_idx
        if len(idx):
            pid = ids.reshape(-1)[idx]
            alb = self.lut[pid]
            nrm = g.normals.reshape(-1, 3)[idx]
            l_cam = (Rwc.T @ L.sun_dir).astype(np.float32)
            k = L.ambient + L.sun * np.maximum(nrm @ l_cam, 0.0)
            if spot:
                zf = g.z.reshape(-1)[idx]
                P = D.reshape(-1, 3)[idx] * zf[:, None]
                v = Lc - P
                d2 = np.sum(v * v, -1)
                k = k + L.spot_power * np.maximum(np.sum(nrm * v, -1) / np.sqrt(d2 + 1e-6),
                                                  0) / (d2 + 0.3)
            lin = alb * k[:, None] * L.exposure
            dn = np.clip(255.0 * np.sqrt(np.clip(lin, 0, 1)) + 0.5, 0, 255).astype(np.uint8)
            out.reshape(-1, 3)[idx] = dn
        if not g.covered:
            out[ids < 0] = 0
        return out
