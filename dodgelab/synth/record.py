"""Write one synthetic trial as the ROS 2 MCAP a real rig records (the I/O edge)."""

from __future__ import annotations

import heapq
import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from dodgelab.config import SynthConfig
from dodgelab.errors import ConfigError
from dodgelab.log import msgs as M  # noqa: N812
from dodgelab.log.msgs import MsgFactory
from dodgelab.log.png import encode_png16
from dodgelab.log.writer import McapBagWriter
from dodgelab.synth import sensors as S  # noqa: N812
from dodgelab.synth.scenario import Scenario
from dodgelab.synth.scene import SceneRenderer
from dodgelab.synth.world import (
    EPOCH_NS,
    T_UAV_CAM,
    TrialPlan,
    miss_distance,
    plan_trial,
    planner_map,
    trial_seed,
    wrist_marker,
    wrist_peak_time,
)
from dodgelab.types import CameraModel, Keypoints2D, Person2D

CAM_FRAME = "camera_color_optical_frame"
TOPIC_RGB = "/camera/camera/color/image_raw"
TOPIC_RGB_C = "/camera/camera/color/image_raw/compressed"
TOPIC_DEPTH = "/camera/camera/aligned_depth_to_color/image_raw"
TOPIC_DEPTH_C = "/camera/camera/aligned_depth_to_color/image_raw/compressedDepth"
TOPIC_INFO = "/camera/camera/color/camera_info"
TOPIC_TF_STATIC = "/tf_static"
TOPIC_KPTS = "/dodgelab/detector/keypoints"
TOPIC_GT_JOINTS = "/dodgelab/gt/joints"
TOPIC_GT_RELEASE = "/dodgelab/gt/release"
TOPIC_GT_PROJ = "/dodgelab/gt/projectile"
METADATA_NAME = "dodgelab.scenario"


def mocap_topic(body: str) -> str:
    return f"/vrpn_mocap/{body}/pose"


def camera_model(cfg: SynthConfig) -> CameraModel:
    K = np.array([[cfg.fx, 0, cfg.cx], [0, cfg.fy, cfg.cy], [0, 0, 1.0]])
    return CameraModel(cfg.width, cfg.height, K, np.zeros(5), "plumb_bob", CAM_FRAME)


def _quat(R: np.ndarray) -> np.ndarray:
    """Quaternion(s) xyzw of rotation matrix/matrices ``R`` ((3, 3) or (N, 3, 3))."""
    from scipy.spatial.transform import Rotation
    return Rotation.from_matrix(R).as_quat()


class _Queue:
    """Small messages merged in log-time order with the camera frames."""

    def __init__(self, w: McapBagWriter):
        self.w = w
        self.h: list[tuple[int, int, str, str, Any]] = []
        self.seq = 0

    def push(self, log_ns: int, topic: str, msgtype: str, msg: Any) -> None:
        heapq.heappush(self.h, (int(log_ns), self.seq, topic, msgtype, msg))
        self.seq += 1

    def flush(self, until_ns: int | None = None) -> None:
        while self.h and (until_ns is None or self.h[0][0] <= until_ns):
            t, _, topic, mt, msg = heapq.heappop(self.h)
            self.w.write(topic, mt, msg, t)


def trial_stamp0(scn: Scenario) -> int:
    """First stamp (ns) of trial ``scn``: a fixed epoch plus the trial index in seconds."""
    return EPOCH_NS + int(scn.index) * 10**9


def scenario_record(plan: TrialPlan) -> dict[str, Any]:
    """The scenario metadata (factors + what the synthesis drew), JSON-able."""
    scn = plan.scenario
    rec: dict[str, Any] = {"scenario": scn.to_dict(), "speed_nominal_mps": scn.speed(),
                           "mocap_clock_offset_s": plan.mocap_offset_s,
                           "t0_ns": trial_stamp0(scn), "duration_s": plan.duration,
                           "uav_mode": scn.kind, "attackers": []}
    for a in plan.actors:
        rec["attackers"].append({"origin": a.origin.tolist(), "yaw": a.yaw, "hand": a.hand,
                                 "height_m": a.body.height})
    md = miss_distance(plan)
    rec["throws"] = [{
        "t_release_s": f.t_release, "p0": f.p0.tolist(), "v0": f.v0.tolist(),
        "release_speed_mps": float(np.linalg.norm(f.v0)),
        "wrist_speed_mps": float(np.linalg.norm(f.wrist_v)),
        "gain": float(np.linalg.norm(f.v0) / max(np.linalg.norm(f.wrist_v), 1e-9)),
        "ball_wrist_angle_deg": float(np.degrees(np.arccos(np.clip(
            np.dot(f.v0, f.wrist_v) / max(np.linalg.norm(f.v0) * np.linalg.norm(f.wrist_v),
                                          1e-12), -1.0, 1.0)))),
        "release_minus_wrist_peak_s": f.t_release - wrist_peak_time(plan.actors[f.actor],
                                                                    f.t_release),
        "aim_point": f.aim_point.tolist(), "t_land_s": f.t_land if np.isfinite(f.t_land) else None,
        "projectile": f.projectile.name, "k_drag": f.projectile.k, "actor": f.actor,
        "miss_distance_m": md[i],
        "t_accel_s": plan.actors[f.actor].throw.t_accel if plan.actors[f.actor].throw else None,
        "t_windup_s": plan.actors[f.actor].throw.t_windup if plan.actors[f.actor].throw else None,
    } for i, f in enumerate(plan.flights)]
    rec["planner_map"] = planner_map(plan)  # planning.obstacles entries (J_o)
    rec["gesture"] = plan.scenario.gesture
    if "feint_t_s" in plan.extra:
        rec["feint_t_s"] = plan.extra["feint_t_s"]
    rec["boxes"] = [{"center": b.center.tolist(), "size": (2 * b.half).tolist(), "yaw": b.yaw}
                    for b in plan.boxes]
    return rec


def _jpeg(ts: Any, f: MsgFactory, t_ns: int, rgb: np.ndarray, quality: int) -> Any:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    assert ok
    return f.T[M.COMPRESSED_IMAGE](header=f.header(t_ns, CAM_FRAME),
                                   format="rgb8; jpeg compressed bgr8",
                                   data=np.frombuffer(buf.tobytes(), np.uint8))


def _cdepth(f: MsgFactory, t_ns: int, depth_mm: np.ndarray, level: int,
            deflate: str = "isal") -> Any:
    """compressedDepth message: the 12-byte header (zeros) and a 16-bit PNG (``deflate``
    is 'isal' or 'zlib', checked by :func:`synth_trial`)."""
    if deflate == "isal":
        png = np.frombuffer(encode_png16(depth_mm, level), np.uint8)
    else:
        # libpng via OpenCV. zlib RLE strategy: on terraced stereo depth it is both
        # faster and smaller than the default. Row filters: libpng's "fast" set
        # (none/sub/up, chosen per row) instead of all five: ~30 % less encode time for
        # ~3-5 % more bytes (Paeth/average rarely win on terraced depth and cost the most
        # to evaluate). Lossless either way. (The order matters: IMWRITE_PNG_COMPRESSION
        # resets the strategy, so it comes first.)
        ok, buf = cv2.imencode(".png", depth_mm, [
            cv2.IMWRITE_PNG_COMPRESSION, int(level),
            cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE,
            cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FAST_FILTERS])
        assert ok
        png = np.frombuffer(buf.tobytes(), np.uint8)
    data = np.concatenate([np.zeros(12, np.uint8), png])
    return f.T[M.COMPRESSED_IMAGE](header=f.header(t_ns, CAM_FRAME),
                                   format="16UC1; compressedDepth png", data=data)


def synth_trial(scn: Scenario, path: str | Path, cfg: SynthConfig | None = None,
                transport: str | None = None, noise: bool = True) -> dict[str, Any]:
    """Synthesise trial ``scn`` into the bare MCAP ``path``; return its scenario record.

    ``transport`` overrides ``scn.transport`` (``raw`` or ``compressed``); ``noise=False``
    records exact sensors (for tests). Same scenario -> same bytes.
    """
    cfg = cfg or SynthConfig()
    if cfg.png_deflate not in ("isal", "zlib"):
        raise ConfigError(f"synth.png_deflate = {cfg.png_deflate!r}; use 'isal' or 'zlib'")
    if not 0.0 <= cfg.depth_noise_static_frac <= 1.0:
        raise ConfigError(f"synth.depth_noise_static_frac = {cfg.depth_noise_static_frac!r}; "
                          "use a share of the variance in [0, 1]")
    if not cfg.keypoint_error_corr_s >= 0.0:
        raise ConfigError(f"synth.keypoint_error_corr_s = {cfg.keypoint_error_corr_s!r}; "
                          "use a correlation time >= 0 s (0 = a fresh error every frame)")
    plan = plan_trial(scn, cfg)
    transport = transport or scn.transport
    seeds = plan.seeds
    rng_img = np.random.default_rng(seeds[2])
    rng_det = np.random.default_rng(seeds[3])
    rng_moc = np.random.default_rng(seeds[4])
    cam = camera_model(cfg)
    f = MsgFactory()
    t0 = trial_stamp0(scn)
    n_frames = int(np.floor(plan.duration * cfg.camera_rate_hz + 1e-9))
    t_cam = np.arange(n_frames) / cfg.camera_rate_hz
    n_moc = int(np.floor(plan.duration * cfg.mocap_rate_hz + 1e-9))
    t_moc = np.arange(n_moc) / cfg.mocap_rate_hz

    def ns(t: float) -> int:
        return t0 + int(round(t * 1e9))

    rec = scenario_record(plan)
    renderer = SceneRenderer(plan)
    dm = S.DepthModel(f=cfg.fx, baseline=cfg.depth_baseline_m, subpixel=cfg.depth_subpixel,
                      steps=cfg.depth_disparity_steps, cell=cfg.depth_noise_cell_px,
                      z_min=cfg.depth_min_m, z_max=cfg.depth_max_m,
                      static_frac=cfg.depth_noise_static_frac)
    # the frozen share of the stereo noise, from its own stream (the 8th child of the
    # trial's seed: the first seven, and so every other draw, are unchanged by it)
    static = S.static_grid(np.random.default_rng(trial_seed(scn.seed, scn.index).spawn(8)[7]),
                           cfg.height, cfg.width, cfg.depth_noise_cell_px)
    det = S.DetectorModel(cfg.keypoint_oks_scale, cfg.keypoint_miss_rate,
                          cfg.keypoint_swap_rate, cfg.keypoint_latency_ms,
                          cfg.keypoint_latency_sd_ms, cfg.keypoint_blur_score_px,
                          tuple(cfg.keypoint_occluded_score), cfg.keypoint_error_corr_s,
                          1.0 / cfg.camera_rate_hz)
    exposure_s = exposure_time(plan, cfg, np.random.default_rng(seeds[6]))
    rec["exposure_ms"] = exposure_s * 1e3
    uv_vel = _image_velocities(plan, t_cam, cfg)
    bank = S.NoiseBank(rng_img, cfg.height, cfg.width, plan.lighting.read_noise + 2.0)
    quality = {"dim": 0.75, "overexposed": 0.9, "spot": 0.95}.get(plan.lighting.name, 1.0)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # raw frames are noisy pixels: zstd level 1 compresses them as well as mcap's default
    # level 3 (within 0.5 %) in about half the time
    with McapBagWriter(path, zstd_level=1 if transport == "raw" else 3) as w:
        w.metadata_json(METADATA_NAME, rec)
        q = _Queue(w)
        # static mount
        tf = f.transform_stamped(ns(0.0), "uav", CAM_FRAME, T_UAV_CAM[:3, 3],
                                 _quat(T_UAV_CAM[:3, :3]))
        q.push(ns(0.0), TOPIC_TF_STATIC, M.TF_MESSAGE, f.tf_message([tf]))
        # mocap (its clock runs offset from the camera's by a constant)
        off = plan.mocap_offset_s
        sig = cfg.mocap_noise_m
        p_u, R_u = plan.uav_pose(t_moc)
        q_u = _quat(R_u) if len(R_u) else np.zeros((0, 4))  # one batch (same values)
        bodies: list[tuple[str, np.ndarray, np.ndarray, np.ndarray]] = [
            ("uav", p_u, q_u, np.ones(n_moc, bool))]
        thrower = plan.actors[0]
        p_w, q_w = wrist_marker(thrower, t_moc, tuple(cfg.wrist_marker_offset_m))
        bodies.append(("wrist", p_w, q_w, np.ones(n_moc, bool)))
        for i, fl in enumerate(plan.flights):
            a = plan.actors[fl.actor]
            hand = a.points(t_moc)[f"hand_{a.hand}"]
            pb, vb, infl = fl.state(t_moc, hand_pos=hand)
            Pc = _in_view(plan, t_moc, pb, cfg)
            name = "ball" if i == 0 else f"ball{i + 1}"
            bodies.append((name, pb, np.tile([0.0, 0.0, 0.0, 1.0], (n_moc, 1)), infl))
            gt_topic = TOPIC_GT_PROJ if i == 0 else f"{TOPIC_GT_PROJ}{i + 1}"
            for j, t in enumerate(t_moc):
                q.push(ns(t), gt_topic, M.PROJECTILE_STATE,
                       f.projectile_state(ns(t), pb[j], vb[j], bool(infl[j]), bool(Pc[j])))
            q.push(ns(fl.t_release), TOPIC_GT_RELEASE, M.RELEASE_EVENT,
                   f.release_event(ns(fl.t_release), fl.actor, a.hand, fl.p0, fl.v0))
        if not plan.flights and scn.kind != "tracking":
            # feint / idle: the ball stays in the attacker's hand all along
            a = plan.actors[0]
            hand = a.points(t_moc)[f"hand_{a.hand}"]
            Pc = _in_view(plan, t_moc, hand, cfg)
            bodies.append(("ball", hand, np.tile([0.0, 0.0, 0.0, 1.0], (n_moc, 1)),
                           np.ones(n_moc, bool)))
            for j, t in enumerate(t_moc):
                q.push(ns(t), TOPIC_GT_PROJ, M.PROJECTILE_STATE,
                       f.projectile_state(ns(t), hand[j], np.zeros(3), False, bool(Pc[j])))
        for name, P, Q, on in bodies:
            noise_p = rng_moc.normal(0.0, sig, P.shape)
            drop = rng_moc.random(len(P)) < cfg.mocap_dropout
            topic = mocap_topic(name)
            for j, t in enumerate(t_moc):
                if not on[j] or drop[j]:
                    continue
                st = ns(t + off)
                q.push(st, topic, M.POSE_STAMPED, f.pose_stamped(st, "world", P[j] + noise_p[j], Q[j]))  # noqa: E501
        # camera frames (poses and skeletons for all frames in one vectorised batch)
        renderer.precompute(t_cam)
        det_state: list[dict] = [{} for _ in plan.actors]  # AR(1) detector error per person
        for fi, t in enumerate(t_cam):
            st = ns(t)
            g = renderer.geometry(float(t))
            dn = renderer.colour(g)
            rgb = S.colour_sensor(dn, bank, noise)
            dark = renderer.dark_mask(g)
            depth = S.depth_sensor(g.z, g.ids, dark, dm, rng_img, noise, static)
            # detector on every person
            Rwc, o = g.T_world_cam[:3, :3], g.T_world_cam[:3, 3]
            persons = []
            for ai, Jw in enumerate(g.joints_world):
                Pc = (Jw - o) @ Rwc
                uv = renderer.raster.project(Pc)
                clipped = _clipped_fraction(rgb, uv) if plan.lighting.name == "overexposed" else 0.0
                kuv, score, found, _ = S.detect(Pc, uv, g.z, det, rng_det, quality, clipped,
                                                (cfg.width, cfg.height), uv_vel[ai][fi],
                                                exposure_s, det_state[ai])
                if noise is False:
                    kuv, score, found = uv.astype(np.float32), np.ones(17, np.float32), True
                if found:
                    # float64: MsgFactory slices uv[:, 0], which must become a contiguous copy
                    persons.append(Person2D(ai, kuv.astype(np.float64), score))
            lat = S.latency_ms(det, rng_det)
            q.push(st + int(round(lat * 1e6)), TOPIC_KPTS, M.KEYPOINTS_2D,
                   f.keypoints2d(Keypoints2D(st, persons, lat), CAM_FRAME))
            q.push(st, TOPIC_GT_JOINTS, M.JOINTS_3D,
                   f.joints3d(st, [(ai, Jw, np.ones(17, bool))
                                   for ai, Jw in enumerate(g.joints_world)]))
            log = st + int(round(cfg.camera_transport_ms * 1e6))
            q.flush(log)
            if transport == "raw":
                w.write(TOPIC_RGB, M.IMAGE, f.image(st, CAM_FRAME, rgb, "rgb8"), log)
                w.write(TOPIC_DEPTH, M.IMAGE, f.image(st, CAM_FRAME, depth, "16UC1"), log)
            else:
                w.write(TOPIC_RGB_C, M.COMPRESSED_IMAGE, _jpeg(None, f, st, rgb,
                                                               scn.jpeg_quality), log)
                w.write(TOPIC_DEPTH_C, M.COMPRESSED_IMAGE, _cdepth(f, st, depth, cfg.png_level,
                                                             cfg.png_deflate), log)
            w.write(TOPIC_INFO, M.CAMERA_INFO, f.camera_info(st, cam), log)
        q.flush()
    return rec


def exposure_time(plan: TrialPlan, cfg: SynthConfig, rng: np.random.Generator) -> float:
    """Colour exposure (s) of a trial: drawn in ``cfg.exposure_ms``, longer in dim light."""
    e = rng.uniform(*cfg.exposure_ms) * 1e-3
    name = plan.lighting.name
    if name == "dim":
        e *= 2.0
    elif name in ("spot", "overexposed"):
        e *= 0.5
    return float(min(e, 1.0 / cfg.camera_rate_hz))


def _image_velocities(plan: TrialPlan, t: np.ndarray, cfg: SynthConfig,
                      h: float = 2e-3) -> list[np.ndarray]:
    """Image velocity (px/s) of every actor's joints at frame times ``t``: (F, 17, 2) each,
    from projections at ``t -+ h`` (camera motion included)."""
    if not len(t):
        return [np.zeros((0, 17, 2)) for _ in plan.actors]
    tt = np.concatenate([t - h, t + h])
    p_u, R_u = plan.uav_pose(tt)
    Rc = R_u @ T_UAV_CAM[:3, :3]
    oc = p_u + np.einsum("nij,j->ni", R_u, T_UAV_CAM[:3, 3])
    out = []
    for a in plan.actors:
        J = a.points(tt)["joints"]  # (2F, 17, 3)
        Pc = np.einsum("nji,nkj->nki", Rc, J - oc[:, None, :])
        z = np.maximum(Pc[..., 2], 0.05)
        uv = np.stack([cfg.fx * Pc[..., 0] / z + cfg.cx, cfg.fy * Pc[..., 1] / z + cfg.cy], -1)
        n = len(t)
        out.append((uv[n:] - uv[:n]) / (2 * h))
    return out


def _in_view(plan: TrialPlan, t: np.ndarray, P: np.ndarray, cfg: SynthConfig) -> np.ndarray:
    """Whether points ``P`` (N,3) at times ``t`` are inside the camera's field of view."""
    p_u, R_u = plan.uav_pose(t)
    Rc = R_u @ T_UAV_CAM[:3, :3]
    oc = p_u + np.einsum("nij,j->ni", R_u, T_UAV_CAM[:3, 3])
    Pc = np.einsum("nji,nj->ni", Rc, P - oc)
    z = Pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = cfg.fx * Pc[:, 0] / z + cfg.cx
        v = cfg.fy * Pc[:, 1] / z + cfg.cy
    return (z > 0.1) & (z < cfg.depth_max_m) & (u >= 0) & (u < cfg.width) & (v >= 0) & \
        (v < cfg.height)


def _clipped_fraction(rgb: np.ndarray, uv: np.ndarray) -> float:
    """Fraction of saturated pixels in the person's keypoint box (overexposure)."""
    H, W = rgb.shape[:2]
    u0, v0 = np.clip(np.floor(uv.min(0)).astype(int), 0, [W - 1, H - 1])
    u1, v1 = np.clip(np.ceil(uv.max(0)).astype(int) + 1, 1, [W, H])
    if u1 <= u0 or v1 <= v0:
        return 0.0
    patch = rgb[v0:v1, u0:u1]
    return float(np.mean(patch.min(-1) >= 250))


def dumps(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))
