"""``outputs.mcap``: a replay's outputs as ROS 2 messages, for Foxglove/Lichtblick or Rerun.

Topics (all in frame ``world``; log time = when the output existed in the replay,
``header.stamp`` = the stamp of the data it was computed from), one message per:

- ``/dodgelab/joints3d`` (dodgelab_msgs/Joints3D): perception output with joints;
- ``/dodgelab/candidates`` (dodgelab_msgs/Candidates, with alpha, beta, gamma):
  perception output with new candidates;
- ``/dodgelab/envelopes`` (visualization_msgs/MarkerArray): same; per candidate a
  LINE_STRIP (ns ``trajectory``) and SPHEREs of diameter 2(R(θ)+R_s) (ns ``envelope/k``);
- ``/dodgelab/plan`` (nav_msgs/Path): accepted plan, logged at ``t_active_s``;
- ``/dodgelab/sim/uav/pose`` (geometry_msgs/PoseStamped): sim step, decimated to ≤ 200 Hz;
- ``/dodgelab/distance`` (std_msgs/Float64): UAV–projectile distance sample;
- ``/dodgelab/events`` (dodgelab_msgs/Event): non-null event.
- Baseline (``--system lu2022``) traces only, registered only when there is one:
  ``/dodgelab/baseline/tracks`` (visualization_msgs/MarkerArray, ns ``track``: a SPHERE
  per confirmed 3D-SORT track at its filter position, id = track id) and
  ``/dodgelab/baseline/predictions`` (MarkerArray, ns ``prediction``: the track's
  predicted trajectory as a LINE_STRIP), per perception output with a confirmed track,
  logged at ``t_visible_s`` with ``header.stamp = t_s`` and a lifetime of
  :data:`BALL_LIFETIME_S`.

Candidates and envelopes are logged at ``t_visible_s`` with ``header.stamp = t_s``;
non-finite candidates (which the threat model drops too) are left out.
Each candidate's markers are ADDed once with a lifetime that ends when the candidate
expires (``t_release + survival``), so a viewer shows exactly the candidates still
flying; candidates already expired when published get no markers (a ROS lifetime of 0
would mean "forever"). The file is byte-identical for the same trace.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dodgelab.log import cdr
from dodgelab.log import msgs as M  # noqa: N812
from dodgelab.log.writer import McapBagWriter
from dodgelab.sim.trace import ReplayTrace
from dodgelab.threat.ballistic import predict
from dodgelab.threat.ivory import is_finite_candidate, radius
from dodgelab.types import ReleaseCandidate

FRAME = "world"
T_JOINTS = "/dodgelab/joints3d"
T_CANDIDATES = "/dodgelab/candidates"
T_ENVELOPES = "/dodgelab/envelopes"
T_PLAN = "/dodgelab/plan"
T_UAV_POSE = "/dodgelab/sim/uav/pose"
T_DISTANCE = "/dodgelab/distance"
T_EVENTS = "/dodgelab/events"

#: (topic, msgtype) in registration order: channel and schema ids never depend on data.
TOPICS: tuple[tuple[str, str], ...] = (
    (T_JOINTS, M.JOINTS_3D),
    (T_CANDIDATES, M.CANDIDATES),
    (T_ENVELOPES, M.MARKER_ARRAY),
    (T_PLAN, M.PATH),
    (T_UAV_POSE, M.POSE_STAMPED),
    (T_DISTANCE, M.FLOAT64),
    (T_EVENTS, M.EVENT),
)
_RANK = {t: i for i, (t, _) in enumerate(TOPICS)}
T_BALL_TRACKS = "/dodgelab/baseline/tracks"
T_BALL_PREDICTIONS = "/dodgelab/baseline/predictions"
BALL_TOPICS: tuple[tuple[str, str], ...] = ((T_BALL_TRACKS, M.MARKER_ARRAY),
                                            (T_BALL_PREDICTIONS, M.MARKER_ARRAY))
_RANK.update({t: len(TOPICS) + i for i, (t, _) in enumerate(BALL_TOPICS)})
#: How long a baseline track marker stays up (a few frames: the next output replaces it).
BALL_LIFETIME_S = 0.1
_BALL_RGBA = (0.82, 1.0, 0.16, 0.9)

#: Highest rate of ``/dodgelab/sim/uav/pose``.
MAX_POSE_HZ = 200.0
#: Sampling of a candidate's predicted trajectory (line strip) and of its ivory spheres.
TRAJ_STEP_S = 0.02
SPHERE_STEP_S = 0.1
DEFAULT_GRAVITY = 9.81

#: The ``ros2msg`` schema texts of every type above, precomputed (rosbags' stock Humble
#: store + dodgelab_msgs, as :func:`render_msgdefs` makes them; a test keeps them equal), so
#: writing ``outputs.mcap`` builds no type store.
MSGDEFS_FILE = Path(__file__).resolve().parents[1] / "schemas" / "outputs_msgdefs.json"

_Q_ID = np.array([0.0, 0.0, 0.0, 1.0])
_TRAJ_RGBA = (1.0, 0.45, 0.0, 0.9)
_SPHERE_RGBA = (1.0, 0.6, 0.1, 0.15)


@dataclass(frozen=True)
class CandidateSamples:
    """A candidate's predicted flight sampled at trial times ``t_s`` (from its release)."""

    t_s: np.ndarray  # (n,) trial-relative times t_l + θ
    positions: np.ndarray  # (n, 3) eq. 2
    radii: np.ndarray  # (n,) R(θ) + R_s


def gravity_of(trace: ReplayTrace) -> float:
    """g used for the candidates' ballistic model: ``trace.extra['gravity']`` or 9.81."""
    return float(trace.extra.get("gravity", DEFAULT_GRAVITY))


def sample_candidate(trace: ReplayTrace, c: ReleaseCandidate, step_s: float) -> CandidateSamples:
    """Sample candidate ``c`` over θ ∈ [0, T_s] every ``step_s`` (end point included).

    Uses the threat model's own ballistic prediction (eq. 2, :mod:`dodgelab.threat.ballistic`)
    and ivory radius (eq. 3, :func:`dodgelab.threat.ivory.radius`) with
    ``trace.ivory``/``safety_radius_m``.
    """
    Ts = max(float(c.survival_s), 0.0)
    n = max(2, int(math.ceil(Ts / step_s - 1e-9)) + 1)
    theta = np.minimum(np.arange(n) * step_s, Ts)
    a, b, g = trace.ivory
    p = predict(np.asarray(c.p0, float).reshape(3), np.asarray(c.v0, float).reshape(3),
                theta, gravity_of(trace))  # (n, 3)
    return CandidateSamples(t_s=float(c.t_release_s) + theta, positions=p,
                            radii=radius(theta, float(a), float(b), float(g))
                            + float(trace.safety_radius_m))


def pose_indices(t: np.ndarray, max_hz: float = MAX_POSE_HZ) -> np.ndarray:
    """Indices of ``t`` kept so the rate stays ≤ ``max_hz`` (uniform stride, last kept)."""
    n = int(t.shape[0])
    if n < 2:
        return np.arange(n)
    dt = float(np.median(np.diff(t)))
    stride = max(1, int(math.ceil((1.0 / max_hz) / dt - 1e-9))) if dt > 0 else 1
    idx = np.arange(0, n, stride)
    return idx if idx[-1] == n - 1 else np.append(idx, n - 1)


def _ns(t0_ns: int, t_s: float) -> int:
    return max(0, int(t0_ns) + round(float(t_s) * 1e9))


def ns_many(t0_ns: int, t_s: np.ndarray) -> list[int]:
    """:func:`_ns` of every time in ``t_s`` at once (``round`` and ``np.rint`` both round
    half to even; the products are far below 2**53)."""
    rel = np.rint(np.asarray(t_s, float) * 1e9)
    if not len(rel) or not np.all(np.abs(rel) < 2.0**53):
        return [_ns(t0_ns, t) for t in np.asarray(t_s, float).tolist()]
    return np.maximum(int(t0_ns) + rel.astype(np.int64), 0).tolist()


def _envelope_markers(arr: cdr.MarkerArrayWriter, trace: ReplayTrace, stamp_ns: int,
                      log_s: float, k: int, c: ReleaseCandidate) -> None:
    life_s = float(c.t_release_s) + float(c.survival_s) - log_s
    if not (life_s > 0.0 and math.isfinite(life_s)):
        return
    life_ns = max(1, round(life_s * 1e9))
    line = sample_candidate(trace, c, TRAJ_STEP_S)
    arr.add(stamp_ns, "trajectory", k, 4, points=line.positions, scale=(0.02, 0, 0),
            rgba=_TRAJ_RGBA, lifetime_ns=life_ns, frame_id=FRAME)
    sph = sample_candidate(trace, c, SPHERE_STEP_S)
    d = 2.0 * np.asarray(sph.radii, float)
    arr.add_points(stamp_ns, f"envelope/{k}", range(len(d)), 2, sph.positions,
                   np.repeat(d[:, None], 3, axis=1), rgba=_SPHERE_RGBA, lifetime_ns=life_ns,
                   frame_id=FRAME)


def ball_messages(trace: ReplayTrace) -> list[tuple[int, str, bytes]]:
    """``(log_time_ns, topic, CDR bytes)`` of the baseline's tracks and predictions
    (module doc); empty for a trace without ball threats."""
    t0 = int(trace.t0_ns)
    out: list[tuple[int, str, bytes]] = []
    life = round(BALL_LIFETIME_S * 1e9)
    for rec in trace.perception:
        ths = [th for th in rec.threats if getattr(th, "track_p", None) is not None]
        if not ths:
            continue
        stamp, log = _ns(t0, rec.t_s), _ns(t0, rec.t_visible_s)
        d = 0.067  # tennis ball
        tracks, preds = cdr.MarkerArrayWriter(), cdr.MarkerArrayWriter()
        for th in ths:
            tracks.add(stamp, "track", int(th.track_id), 2,
                       position=np.asarray(th.track_p, float), scale=(d, d, d),
                       rgba=_BALL_RGBA, lifetime_ns=life, frame_id=FRAME)
        for th in ths:
            preds.add(stamp, "prediction", int(th.track_id), 4, points=np.asarray(th.p, float),
                      scale=(0.015, 0, 0), rgba=_BALL_RGBA, lifetime_ns=life, frame_id=FRAME)
        out.append((log, T_BALL_TRACKS, tracks.bytes()))
        out.append((log, T_BALL_PREDICTIONS, preds.bytes()))
    return out


def _messages(trace: ReplayTrace) -> list[tuple[int, int, int, str, bytes]]:
    """``(log_time_ns, topic rank, sequence, topic, CDR bytes)`` for every output message,
    encoded straight from the trace's arrays (:mod:`dodgelab.log.cdr`)."""
    t0 = int(trace.t0_ns)
    out: list[tuple[int, int, int, str, bytes]] = []

    def add(log_ns: int, topic: str, data: bytes) -> None:
        out.append((log_ns, _RANK[topic], len(out), topic, data))

    k = 0
    for rec in trace.perception:
        stamp, log = _ns(t0, rec.t_s), _ns(t0, rec.t_visible_s)
        if rec.joints:
            add(log, T_JOINTS, cdr.encode_joints3d(stamp, list(rec.joints), frame_id=FRAME))
        cands = [c for c in rec.new_candidates if is_finite_candidate(c)]
        if cands:
            add(log, T_CANDIDATES, cdr.encode_candidates(stamp, t0, cands, trace.ivory,
                                                         frame_id=FRAME))
            arr = cdr.MarkerArrayWriter()
            for c in cands:
                _envelope_markers(arr, trace, stamp, rec.t_visible_s, k, c)
                k += 1
            add(log, T_ENVELOPES, arr.bytes())
    for plan in trace.plans:
        if not plan.accepted:
            continue
        stamps = ns_many(t0, plan.stamps_s)
        add(_ns(t0, plan.t_active_s), T_PLAN,
            cdr.encode_path(_ns(t0, plan.t_s), np.asarray(plan.positions, float), stamps, FRAME))
    sim_t = np.asarray(trace.sim_t, float)
    sim_p = np.asarray(trace.sim_p, float)
    keep = pose_indices(sim_t)
    stamps = ns_many(t0, sim_t[keep])
    for t_ns, data in zip(stamps, cdr.encode_pose_stamped_many(
            stamps, sim_p[keep].reshape(-1, 3), FRAME, _Q_ID.tolist()), strict=True):
        add(t_ns, T_UAV_POSE, data)
    for t, d in zip(np.asarray(trace.distance_t, float).tolist(),
                    np.asarray(trace.distance, float).tolist(), strict=True):
        add(_ns(t0, t), T_DISTANCE, cdr.encode_float64(d))
    events = sorted((float(t), name) for name, t in trace.events.items()
                    if t is not None and math.isfinite(t))
    for t, name in events:
        t_ns = _ns(t0, t)
        add(t_ns, T_EVENTS, cdr.encode_event(t_ns, name, f"t={t:.6f}s"))
    for log_ns, topic, data in ball_messages(trace):
        add(log_ns, topic, data)
    out.sort(key=lambda m: m[:3])
    return out


def render_msgdefs() -> str:
    """The text of :data:`MSGDEFS_FILE`: ``{msgtype: ros2msg schema}`` for every output
    type, from rosbags' stock store with dodgelab_msgs registered."""
    from dodgelab.log.typestore import base_typestore, msgdef

    ts = base_typestore()
    defs = {t: msgdef(ts, t) for t in sorted({t for _, t in TOPICS + BALL_TOPICS})}
    return json.dumps(defs, indent=1, sort_keys=True) + "\n"


@functools.cache
def output_msgdefs() -> dict[str, str]:
    """The committed schema texts of the output types (:data:`MSGDEFS_FILE`)."""
    return dict(json.loads(MSGDEFS_FILE.read_text(encoding="utf-8")))


def write_outputs_mcap(trace: ReplayTrace, path: Path) -> Path:
    """Write ``trace``'s outputs to ``path`` (ROS 2 MCAP, zstd) and return ``path``.

    Messages are in log-time order (ties: topic order of :data:`TOPICS`, then creation
    order); every channel is registered up front (the baseline's two only for a trace
    with ball tracks). The file is written under a ``.part``
    name and renamed, and is byte-identical for the same trace.
    """
    path = Path(path)
    msgs = _messages(trace)
    with McapBagWriter(path, msgdefs=output_msgdefs()) as w:
        ball = any(m[3] in dict(BALL_TOPICS) for m in msgs)
        for topic, msgtype in TOPICS + (BALL_TOPICS if ball else ()):
            w.channel(topic, msgtype)
        w.metadata_json("dodgelab.outputs", {
            "trial": trace.trial, "planner": trace.planner, "t0_ns": int(trace.t0_ns),
            "ivory": [float(x) for x in trace.ivory],
            "safety_radius_m": float(trace.safety_radius_m), "gravity": gravity_of(trace),
            "events": {k: (None if v is None else float(v)) for k, v in trace.events.items()},
        })
        types = dict(TOPICS + BALL_TOPICS)
        for log_ns, _, _, topic, msg in msgs:
            w.write_raw(topic, types[topic], msg, log_ns)
    return path
