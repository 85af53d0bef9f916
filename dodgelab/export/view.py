"""Arms of one trial side by side in one Rerun recording (``dodgelab view``).

Every replay folder holds a compact ``trace.npz`` (:func:`write_trace_npz`, written by
:func:`dodgelab.sim.batch.replay_to_dir`): the tracks, perception outputs (surviving
count, new candidates, first person's joints), accepted plans, solve times and events
of the :class:`~dodgelab.sim.trace.ReplayTrace`, and the baseline's confirmed ball
tracks — what the views need, without images.
:func:`write_side_by_side` turns several of them (one per arm) into one recording: each
arm's entities under ``/<arm>/…`` on the same ``trial_time`` axis, one 3D view with
every flown path (one colour per arm), and one plot per series and one event log with
every arm.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dodgelab.errors import InputNotFoundError, UsageError
from dodgelab.log.png import png16_size
from dodgelab.sim.trace import PerceptionRecord, PlanRecord, ReplayTrace
from dodgelab.types import ReleaseCandidate

#: Depth is logged for every N-th frame (10 Hz at 30 fps). A recording's own 16-bit mm
#: PNG (``compressedDepth``) goes in as it is, at full resolution; any other depth is
#: subsampled by :data:`DEPTH_STRIDE` in both axes (nearest: no mixing across edges)
#: under its own pinhole: raw uint16 depth is the bulk of the file (614 KB a 640x480
#: frame, and sensor noise defeats LZ4), and the views only need it as context.
DEPTH_EVERY = 3
DEPTH_STRIDE = 2
JPEG_QUALITY = 85
TRACE_FILE = "trace.npz"
TRACE_SCHEMA = "dodgelab.trace/1"
#: One colour per arm for the flown UAV (first arm keeps the single-run colour).
ARM_COLORS = ((0, 170, 255), (255, 120, 200), (120, 230, 120), (250, 200, 60),
              (180, 140, 255), (255, 255, 255))


@dataclass
class ViewFrame:
    """What ``replay.rrd`` shows of a camera frame (:func:`view_frame`): its stamp,
    camera, pose, colour as JPEG/PNG bytes and, on every :data:`DEPTH_EVERY`-th frame,
    the depth: the recording's 16-bit mm PNG (``depth_png``, a copy of its bytes) or,
    for any other depth, the depth subsampled by :data:`DEPTH_STRIDE` (``depth_sub``,
    float32 m, a copy); at most one of the two."""

    stamp_ns: int
    camera: Any
    T_world_cam: np.ndarray | None
    rgb_encoded: tuple[str, bytes] | None
    depth_sub: np.ndarray | None
    depth_png: bytes | None = None


def png_passes(png: bytes | memoryview, width: int, height: int) -> bool:
    """Is ``png`` a recorded depth PNG that ``replay.rrd`` takes as it is: its header says
    16-bit grey of the depth's ``width`` x ``height``
    (:func:`~dodgelab.log.png.png16_size`), and it is no larger than the uint16 image
    subsampled by :data:`DEPTH_STRIDE` that would go in its place (the SDK's cost, LZ4
    and copies, grows with the bytes it is handed; a noisy sensor's PNG can be 2-3x that
    size: then the subsampled image costs less)."""
    s = DEPTH_STRIDE
    return (len(png) <= 2 * (-(-width // s)) * (-(-height // s))
            and png16_size(png) == (width, height))


def view_frame(frame: Any, index: int) -> ViewFrame:
    """The :class:`ViewFrame` of ``frame``, the ``index``-th of its replay: the log's own
    JPEG/PNG bytes as they are (raw colour encoded as JPEG at :data:`JPEG_QUALITY`) and,
    on the :data:`DEPTH_EVERY` grid, the recording's depth PNG as it is (when the frame
    carries one, ``frame.depth_png``, that :func:`png_passes`), else the subsampled depth. A
    replay that writes ``replay.rrd`` keeps these instead of the decoded frames (a
    640x480 float depth is 1.2 MB; the view keeps 1/12 of it, or the ~26 KB PNG, on a
    third of the frames)."""
    enc = frame.rgb_encoded
    if enc is None and frame.rgb is not None:
        import cv2

        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR),
                               [int(cv2.IMWRITE_JPEG_QUALITY), JPEG_QUALITY])
        enc = ("image/jpeg", buf.tobytes()) if ok else None
    depth = png = None
    if frame.depth_m is not None and index % DEPTH_EVERY == 0:
        rec = getattr(frame, "depth_png", None)
        h, w = np.shape(frame.depth_m)[:2]
        if rec is not None and png_passes(rec, w, h):
            png = bytes(rec)  # the PNG alone: the message's other bytes are not kept
        else:
            depth = np.asarray(frame.depth_m, np.float32)[::DEPTH_STRIDE, ::DEPTH_STRIDE].copy()
    return ViewFrame(int(frame.stamp_ns), frame.camera, frame.T_world_cam, enc, depth, png)


def _arrays(trace: ReplayTrace) -> dict[str, np.ndarray]:
    pr, pl = trace.perception, list(trace.plans)
    cands = [(p.t_visible_s, c) for p in pr for c in p.new_candidates]
    joints = np.full((len(pr), 17, 3), np.nan)
    valid = np.zeros((len(pr), 17), bool)
    person = np.full(len(pr), -1, np.int64)
    for i, p in enumerate(pr):
        if p.joints:
            pid, J, v = p.joints[0]
            joints[i], valid[i], person[i] = np.asarray(J, float), np.asarray(v, bool), pid
    acc = [p for p in pl if p.accepted and len(p.positions)]
    balls = [(i, th) for i, p in enumerate(pr) for th in p.threats
             if getattr(th, "track_p", None) is not None]
    preds = [np.asarray(th.p, float).reshape(-1, 3) for _, th in balls]
    return {
        "ball_rec": np.array([i for i, _ in balls], np.int64),
        "ball_id": np.array([int(th.track_id) for _, th in balls], np.int64),
        "ball_p": np.array([np.asarray(th.track_p, float) for _, th in balls]).reshape(-1, 3),
        "ball_box": np.array([np.asarray(th.box, float) if th.box is not None
                              else np.full(4, np.nan) for _, th in balls]).reshape(-1, 4),
        "ball_pred_n": np.array([len(x) for x in preds], np.int64),
        "ball_pred": np.concatenate(preds) if preds else np.zeros((0, 3)),
        "sim_t": trace.sim_t, "sim_p": trace.sim_p,
        "recorded_t": trace.recorded_t, "recorded_p": trace.recorded_p,
        "projectile_t": trace.projectile_t, "projectile_p": trace.projectile_p,
        "distance_t": trace.distance_t, "distance": trace.distance,
        "perc_t": np.array([p.t_s for p in pr], float),
        "perc_tv": np.array([p.t_visible_s for p in pr], float),
        "perc_surviving": np.array([p.surviving for p in pr], np.int64),
        "perc_person": person, "perc_joints": joints, "perc_valid": valid,
        "cand_tv": np.array([t for t, _ in cands], float),
        "cand": np.array([[c.t_release_s, *np.asarray(c.p0, float), *np.asarray(c.v0, float),
                           c.survival_s, c.created_s, c.person_id, c.joint]
                          for _, c in cands], float).reshape(-1, 11),
        "plan_t": np.array([p.t_s for p in pl], float),
        "plan_solve_ms": np.array([p.solve_ms for p in pl], float),
        "plan_accepted": np.array([p.accepted for p in pl], bool),
        "acc_t": np.array([p.t_active_s for p in acc], float),
        "acc_n": np.array([len(p.positions) for p in acc], np.int64),
        "acc_p": (np.concatenate([np.asarray(p.positions, float) for p in acc])
                  if acc else np.zeros((0, 3))),
    }


def write_trace_npz(trace: ReplayTrace, path: Path) -> Path:
    """Write the compact trace of ``trace`` to ``path`` (deterministic bytes, via .part)."""
    meta = {"schema": TRACE_SCHEMA, "trial": trace.trial, "planner": trace.planner,
            "system": trace.system, "t0_ns": int(trace.t0_ns),
            "events": {k: (None if v is None else float(v)) for k, v in trace.events.items()},
            "ivory": [float(x) for x in trace.ivory],
            "safety_radius_m": float(trace.safety_radius_m),
            "goal": None if trace.goal is None else [float(x) for x in np.ravel(trace.goal)],
            "gravity": trace.extra.get("gravity")}
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        items = {"meta": np.frombuffer(json.dumps(meta, sort_keys=True).encode(), np.uint8),
                 **_arrays(trace)}
        for name, arr in items.items():
            info = zipfile.ZipInfo(name + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            b = io.BytesIO()
            np.lib.format.write_array(b, np.ascontiguousarray(arr), allow_pickle=False)
            z.writestr(info, b.getvalue(), compresslevel=1)  # speed over size: a view
    tmp = path.with_name(path.name + ".part")
    tmp.write_bytes(buf.getvalue())
    tmp.replace(path)
    return path


def read_trace_npz(path: Path) -> ReplayTrace:
    """The :class:`ReplayTrace` (no images, no keypoints) stored by :func:`write_trace_npz`."""
    try:
        with np.load(path, allow_pickle=False) as z:
            a = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise InputNotFoundError(f"{path}: not a readable trace ({exc})") from None
    meta = json.loads(bytes(a.pop("meta")).decode())
    if meta.get("schema") != TRACE_SCHEMA:
        raise InputNotFoundError(f"{path}: unknown trace schema {meta.get('schema')!r}")
    perception = []
    for i in range(len(a["perc_t"])):
        joints = ([(int(a["perc_person"][i]), a["perc_joints"][i], a["perc_valid"][i])]
                  if a["perc_person"][i] >= 0 else [])
        perception.append(PerceptionRecord(
            t_s=float(a["perc_t"][i]), t_visible_s=float(a["perc_tv"][i]), keypoints=None,
            joints=joints, new_candidates=[], surviving=int(a["perc_surviving"][i]),
            timings_ms={}))
    by_tv = {p.t_visible_s: p for p in perception}
    for tv, c in zip(a["cand_tv"], a["cand"], strict=True):
        rec = by_tv.get(float(tv))
        if rec is not None:
            rec.new_candidates.append(ReleaseCandidate(
                t_release_s=float(c[0]), p0=c[1:4].copy(), v0=c[4:7].copy(),
                survival_s=float(c[7]), created_s=float(c[8]), person_id=int(c[9]),
                joint=int(c[10])))
    plans = [PlanRecord(t_s=float(t), t_active_s=float(t), stamps_s=np.zeros(0),
                        positions=np.zeros((0, 3)), solve_ms=float(ms), evaluations=0,
                        accepted=False)
             for t, ms in zip(a["plan_t"], a["plan_solve_ms"], strict=True)]
    offs = np.concatenate([[0], np.cumsum(a["acc_n"])]).astype(int)
    for k, t in enumerate(a["acc_t"]):  # accepted plans carry the path (solve time 0 here:
        plans.append(PlanRecord(  # the solve-time series comes from the rows above)
            t_s=float(t), t_active_s=float(t), stamps_s=np.zeros(0),
            positions=a["acc_p"][offs[k]:offs[k + 1]], solve_ms=float("nan"), evaluations=0,
            accepted=True))
    if "ball_rec" not in a:  # written before the baseline's tracks were kept
        a.update(ball_rec=np.zeros(0, np.int64), ball_pred_n=np.zeros(0, np.int64))
    po = np.concatenate([[0], np.cumsum(a["ball_pred_n"])]).astype(int)
    for k, i in enumerate(a["ball_rec"]):  # the baseline's confirmed tracks
        box = a["ball_box"][k]
        perception[int(i)].threats.append(BallTrack(
            track_id=int(a["ball_id"][k]), track_p=a["ball_p"][k].copy(),
            p=a["ball_pred"][po[k]:po[k + 1]], box=None if np.isnan(box).any() else box))
    extra = {} if meta.get("gravity") is None else {"gravity": meta["gravity"]}
    return ReplayTrace(
        trial=meta["trial"], planner=meta["planner"], t0_ns=int(meta["t0_ns"]),
        sim_t=a["sim_t"], sim_p=a["sim_p"], sim_v=np.zeros_like(a["sim_p"]),
        recorded_t=a["recorded_t"], recorded_p=a["recorded_p"],
        projectile_t=a["projectile_t"], projectile_p=a["projectile_p"],
        distance_t=a["distance_t"], distance=a["distance"], perception=perception,
        plans=plans, events=meta["events"], ivory=tuple(meta["ivory"]),
        safety_radius_m=meta["safety_radius_m"],
        goal=None if meta["goal"] is None else np.asarray(meta["goal"], float),
        system=meta["system"], extra=extra)


@dataclass
class BallTrack:
    """What the views draw of one of the baseline's confirmed tracks at one output."""

    track_id: int
    track_p: np.ndarray  # (3,) filter position
    p: np.ndarray  # (n, 3) predicted trajectory
    box: np.ndarray | None  # (4,) x0, y0, x1, y1 of the detection that updated it


@dataclass(frozen=True)
class Arm:
    """One arm of the trial: its label (entity root) and its replay folder."""

    label: str
    folder: Path


def find_arms(run_dirs: Sequence[Path], trial: str | None) -> list[Arm]:
    """The replay folder of ``trial`` in each of ``run_dirs``.

    A run dir is a trial folder (``result.json`` inside) or a batch folder
    (``<trial>/result.json`` inside; then ``trial`` is needed unless it holds one trial).
    Arms are labelled by their planner (their system for another system), made unique.
    """
    arms: list[Arm] = []
    for d in run_dirs:
        if (d / "result.json").is_file():
            folder = d
        elif d.is_dir():
            subs = sorted(p.parent for p in d.glob("*/result.json"))
            if trial is not None:
                subs = [p for p in subs if p.name == trial]
            if not subs:
                raise InputNotFoundError(
                    f"{d}: no {'trial ' + repr(trial) if trial else 'replay'} folder "
                    "(<trial>/result.json) inside")
            if len(subs) > 1:
                raise UsageError(f"{d} holds {len(subs)} trials; choose one with --trial")
            folder = subs[0]
        else:
            raise InputNotFoundError(f"{d}: no such folder")
        if not (folder / TRACE_FILE).is_file():
            raise InputNotFoundError(f"{folder}: no {TRACE_FILE}; replay it again with this "
                                     "dodgelab version")
        res = json.loads((folder / "result.json").read_text(encoding="utf-8"))
        if trial is not None and res.get("trial") != trial:
            raise UsageError(f"{folder} is trial {res.get('trial')!r}, not {trial!r}")
        name = str(res.get("planner") if res.get("system", "papt-uad") == "papt-uad"
                   else res.get("system"))
        label = re.sub(r"[^A-Za-z0-9_.-]+", "_", name) or "arm"
        base, k = label, 2
        while label in {a.label for a in arms}:
            label, k = f"{base}_{k}", k + 1
        arms.append(Arm(label, folder))
    trials = {json.loads((a.folder / "result.json").read_text(encoding="utf-8"))["trial"]
              for a in arms}
    if len(trials) > 1:
        raise UsageError(f"the run dirs hold different trials ({', '.join(sorted(trials))}); "
                         "choose one with --trial")
    return arms


def write_side_by_side(arms: Sequence[Arm], out: Path) -> Path:
    """One recording with every arm under ``/<label>`` (module doc); returns ``out``."""
    from dodgelab.export import rerun as er

    if not arms:
        raise UsageError("no arm to show")
    traces = [read_trace_npz(a.folder / TRACE_FILE) for a in arms]
    name = f"{traces[0].trial} / " + " vs ".join(a.label for a in arms)
    import rerun as rr

    log = er.ChunkLog(int(traces[0].t0_ns))
    er._log_properties(log, name, int(traces[0].t0_ns))
    for i, (arm, tr) in enumerate(zip(arms, traces, strict=True)):
        log.prefix = f"/{arm.label}"
        er.log_trace(log, tr, None, sim_color=ARM_COLORS[i % len(ARM_COLORS)], arm=arm.label,
                     properties=False)
    log.prefix = ""
    log.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)  # the root: Z up
    h = hashlib.sha256(name.encode())
    for a in arms:
        h.update((a.folder / TRACE_FILE).read_bytes())
    d = h.hexdigest()
    rid = f"{d[:8]}-{d[8:12]}-{d[12:16]}-{d[16:20]}-{d[20:32]}"
    bp = er.blueprint_chunks(roots=[f"/{a.label}" for a in arms], eye=er.side_eye(traces[0]))
    return er.write_chunks(log.chunks(), out, bp, rid)

