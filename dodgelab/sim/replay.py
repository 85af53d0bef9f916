"""Closed-loop, deterministic replay of one recording with one planner (§IV-C, §IV-D).

Semantics (the README's "What a replay is"):

1. **Perception, open loop.** Frames are processed in stamp order with the recorded
   camera pose of each frame (the images were taken there). The output for a frame
   stamped ``t`` becomes visible at ``t + latency`` where the latency comes from the
   deterministic latency model (``sim.latency_keypoints_ms + sim.latency_papt_ms``), or
   with ``sim.latency = "measured"`` from the measured stage times (then the result is
   marked non-deterministic).
2. **Until the first risk trigger** the UAV *is* its recorded trajectory. At every
   visible perception output the risk test (§III-B-1) checks the UAV position and its
   current plan — before the trigger, the recorded path ``sim.recorded_lookahead_s``
   ahead — against every surviving envelope grown by R_s.
3. **After the trigger** the planner is called at every visible perception output
   with the simulated UAV state; an accepted plan becomes the reference at
   ``t_p + planning latency`` (model: ``latency_plan_ms + evaluations ·
   latency_plan_per_eval_ms``). The UAV model (:mod:`dodgelab.sim.uav`) tracks the
   reference; before the first accepted plan the reference is still the recorded path.
   Plans end at rest at the goal (the recorded path's last point: the hover point of a
   hovering trial), so once no threat survives the UAV carries on to the goal.
4. **The trace.** :func:`run_replay` returns a :class:`~dodgelab.sim.trace.ReplayTrace`
   (flown and recorded UAV, the real projectile — mocap, else the ground-truth topic —
   perception and plan records, the risk-test trigger episodes). Scoring is apart:
   :func:`dodgelab.metrics.result.build_result` turns the trace into ``result.json``
   (d_min, success = d_min ≥ 0.4 m, scorability, false alarms, failure class).

After the first trigger the risk test keeps running on every visible perception output
(on the flown state and the plan being followed) only to *record* later trigger
episodes; it never changes what the UAV does. Triggers less than
``scoring.trigger_merge_s`` apart are one episode.

Nothing here reads the wall clock except to *report* measured times, which never
enter ``result.json`` unless ``latency = "measured"``.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dodgelab.config import Config
from dodgelab.errors import UsageError
from dodgelab.log import RecordingData, open_recording
from dodgelab.log.reader import empty_data
from dodgelab.metrics.dodging import interp_rows, score, uav_projectile_distance
from dodgelab.metrics.result import _percentiles
from dodgelab.planning.protocol import PlannerReport
from dodgelab.scene_map import config_with_map
from dodgelab.sim.batch import trial_id
from dodgelab.sim.latency import LatencyModel
from dodgelab.sim.trace import EVENT_KEYS, PerceptionRecord, PlanRecord, ReplayTrace
from dodgelab.sim.uav import UavModel
from dodgelab.types import RgbdFrame, UavState


class _RecordedPath:
    """The recorded UAV trajectory as a reference: position, velocity, acceleration."""

    def __init__(self, t: np.ndarray, p: np.ndarray, window_s: float = 0.1) -> None:
        self.t = t
        self.p = p
        self.v = np.zeros_like(p)
        self.a = np.zeros_like(p)
        if len(t) < 2:
            return
        # Velocity and acceleration for the takeover state and feed-forward: a cubic
        # Savitzky-Golay fit over ~0.1 s on a uniform resampling (differencing mocap noise
        # twice would hand the UAV model and the planner's head state metres per s^2 of
        # noise). The position reference stays the raw recorded track.
        dt = float(np.median(np.diff(t)))
        grid = np.arange(t[0], t[-1] + 0.5 * dt, dt)
        win = max(5, int(round(window_s / dt)) | 1)
        if len(grid) > win:
            from dodgelab.detlinalg import savgol_filter

            pg = interp_rows(grid, t, p)
            vg = savgol_filter(pg, win, 3, deriv=1, delta=dt, axis=0)
            ag = savgol_filter(pg, win, 3, deriv=2, delta=dt, axis=0)
            self.v = interp_rows(t, grid, vg)
            self.a = interp_rows(t, grid, ag)
        else:
            self.v = np.gradient(p, t, axis=0)

    def _at(self, arr: np.ndarray, ts: np.ndarray) -> np.ndarray:
        return interp_rows(ts, self.t, arr)

    def position(self, ts: np.ndarray) -> np.ndarray:
        return self._at(self.p, np.asarray(ts, float))

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ts = np.array([t])
        return self._at(self.p, ts)[0], self._at(self.v, ts)[0], self._at(self.a, ts)[0]


class _PlanReference:
    """A plan as the UAV model's reference: position, velocity, acceleration at ``t``; at
    rest at its end state from ``t_end`` on. ``batch(ts)`` gives the same rows for many
    times in three evaluations (the plan's evaluation is per time, so the values are
    those of one call per step)."""

    def __init__(self, traj: Any) -> None:
        self.traj = traj

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        traj = self.traj
        if t >= traj.t_end:
            p = np.asarray(traj.evaluate(traj.t_end, 0), float).reshape(3)
            return p, np.zeros(3), np.zeros(3)
        return tuple(np.asarray(traj.evaluate(t, k), float).reshape(3)  # type: ignore
                     for k in range(3))

    def batch(self, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        traj = self.traj
        ts = np.asarray(ts, float)
        n = len(ts)
        P, V, A = (np.asarray(traj.evaluate(ts, k), float).reshape(n, 3) for k in range(3))
        done = ts >= traj.t_end
        if done.any():
            P[done] = np.asarray(traj.evaluate(traj.t_end, 0), float).reshape(3)
            V[done] = 0.0
            A[done] = 0.0
        return P, V, A


@dataclass
class Perceived:
    """One open-loop perception pass over a recording (step 1 of the module docstring):
    what every planner's closed loop of the same trial starts from."""

    rec: Any
    data: RecordingData
    records: list[PerceptionRecord]
    frames: list[Any]  # ViewFrame (export/view.py), kept for replay.rrd
    stages: dict[str, float]
    wall_perc: list[float]
    kp_ms: list[float]
    t0_ns: int
    wall_read_s: float
    used_wall_clock: bool


class PerceptionCache:
    """Perception shared by the replays of one trial with several planners.

    A system whose class sets ``perception_shared = True`` perceives independently of
    the planner it drives (the replay uses the recorded camera pose of every frame, so
    nothing a planner does changes an image or its pose); its :class:`Perceived` is then
    kept here under everything else that shapes it and reused, read-only, by the next
    replay with the same key: the recording (path, size, modification time), system,
    keypoints and options, topics, strictness, kept frames, and the config — the sections
    the system names in ``perception_config`` (all of it when it names none). Closed-loop
    state is never shared: each replay builds its own system and planner and works on
    copies of the perception records. ``max_entries`` bounds what is kept (the oldest
    goes first; None: no bound, 0: nothing is kept).
    """

    def __init__(self, max_entries: int | None = None) -> None:
        self._store: dict[str, Perceived] = {}
        self.max_entries = max_entries
        self.hits = 0

    @staticmethod
    def key(log: str | Path, sys_cls: Any, system: str, keypoints: str, cfg: Config,
            topics: dict[str, str] | None, strict: bool, keep_frames: bool,
            keypoint_options: dict[str, Any] | None) -> str:
        """Everything (but the planner) that shapes one perception pass, as a string."""
        import json

        path = Path(log).resolve()
        try:
            st = path.stat()
            stamp = [st.st_size, st.st_mtime_ns]
        except OSError:
            stamp = None
        full = cfg.to_dict()
        sections = getattr(sys_cls, "perception_config", None)
        used = full if sections is None else {k: full[k] for k in sections}
        return json.dumps([str(path), stamp, system, keypoints, used, topics or {}, strict,
                           keep_frames, keypoint_options or {}], sort_keys=True, default=str)

    def get(self, key: str) -> Perceived | None:
        """The stored pass for ``key`` (None when there is none)."""
        got = self._store.get(key)
        self.hits += got is not None
        return got

    def put(self, key: str, perceived: Perceived) -> None:
        """Keep ``perceived`` for the next replay with ``key`` (within ``max_entries``)."""
        if self.max_entries == 0:
            return
        self._store.pop(key, None)
        self._store[key] = perceived
        while self.max_entries is not None and len(self._store) > self.max_entries:
            self._store.pop(next(iter(self._store)))


def perceive(rec: Any, sysm: Any, latency: LatencyModel, keep_frames: bool,
             need_rgb: bool | str, wall0: float) -> Perceived:
    """Step 1: every frame in stamp order through ``sysm.perceive``; each output visible
    after the latency model's perception latency."""
    data = empty_data()
    records: list[PerceptionRecord] = []
    frames_kept: list[Any] = []  # ViewFrame
    stages = sysm.stage_latency_ms()
    wall_perc: list[float] = []
    t0: int | None = None
    for frame in rec.iter_frames(sink=data, decode_rgb=need_rgb):
        if t0 is None:
            t0 = _t0(rec, frame)
        k0 = time.perf_counter()
        r = sysm.perceive(frame, t0)
        wall_perc.append((time.perf_counter() - k0) * 1e3)
        r.t_visible_s = r.t_s + latency.perception_ms(stages, wall_perc[-1]) * 1e-3
        records.append(r)
        if keep_frames:  # only what replay.rrd shows: 1/12 of the depth, the colour bytes
            from dodgelab.export.view import view_frame

            frames_kept.append(view_frame(frame, len(frames_kept)))
        if frame.rgb is not None or frame.depth_m is not None:
            frame.rgb = None
            frame.depth_m = None
            frame.rgb_encoded = None
    kp_ms = [r.timings_ms["keypoints"] for r in records if "keypoints" in r.timings_ms]
    t0_ns = int(rec.t0_ns) if rec.t0_ns is not None else 0
    return Perceived(rec, data, records, frames_kept, stages, wall_perc, kp_ms, t0_ns,
                     time.perf_counter() - wall0, latency.used_wall_clock)


def run_replay(log: str | Path, planner: str | None = None, keypoints: str = "recorded",
               config: Config | None = None, topics: dict[str, str] | None = None,
               seed: int = 0, keep_frames: bool = False, strict: bool = False,
               keypoint_options: dict[str, Any] | None = None,
               trial: str | None = None, system: str = "papt-uad",
               cache: PerceptionCache | None = None) -> ReplayTrace:
    """Replay ``log`` closed-loop with ``planner``; the trace, not yet scored.

    Score it with :func:`dodgelab.metrics.result.build_result`.

    ``system`` names a :class:`~dodgelab.systems.base.System` (built-in ``papt-uad`` or
    ``lu2022``, an installed ``dodgelab.systems`` entry point, or ``module:Class``): its
    perception, the threats it hands the planner and its risk test. ``planner`` defaults
    to the system's own. Latency is charged by :class:`~dodgelab.sim.latency.LatencyModel`
    only. ``seed`` is recorded and passed on; no built-in stage draws random numbers.
    ``cache`` (a :class:`PerceptionCache`) lets replays of one trial with several planners
    perceive once; the trace is the same as without it.
    """
    from dodgelab.planning.registry import get_planner
    from dodgelab.systems import build_system, check_combination, load_system

    sys_cls = load_system(system)
    planner = planner or sys_cls.default_planner
    cfg = config or Config()
    latency = LatencyModel(cfg.sim)
    wall0 = time.perf_counter()
    shared = cache is not None and bool(getattr(sys_cls, "perception_shared", False))
    ckey = PerceptionCache.key(log, sys_cls, system, keypoints, cfg, topics, strict,
                               keep_frames, keypoint_options) if shared else ""
    perc = cache.get(ckey) if shared and cache is not None else None
    reused = perc is not None
    if perc is None:
        rec = open_recording(log, topics=topics, config=cfg.log, strict=strict)
        rec.require(["uav", "depth", "camera_info", "tf_static"]
                    + list(sys_cls.required_roles(keypoints)))
    # J_o: the planner's map from the trial metadata (a map file or config obstacles win)
    cfg, _ = config_with_map(cfg, _scenario(rec if perc is None else perc.rec))
    plan_obj = get_planner(planner, cfg)
    check_combination(planner, system, plan_obj)
    if hasattr(plan_obj, "reset"):
        plan_obj.reset()
    sysm = build_system(system, cfg, plan_obj, keypoints=keypoints,
                        keypoint_options=keypoint_options)
    trial = trial or trial_id(Path(log))

    # ---- 1. perception, open loop, one pass over the recording (or the shared one) -------
    if perc is None:
        # a view takes the log's JPEG/PNG as it is: only raw colour is decoded for it
        perc = perceive(rec, sysm, latency, keep_frames,
                        True if sys_cls.needs_rgb(keypoints) else
                        ("raw" if keep_frames else False), wall0)
        if shared and cache is not None:
            cache.put(ckey, perc)
    elif perc.used_wall_clock:
        latency.used_wall_clock = True
    rec, data, stages, wall_perc, kp_ms = (perc.rec, perc.data, perc.stages, perc.wall_perc,
                                           perc.kp_ms)
    frames_kept = perc.frames
    # the closed loop writes into its records (``surviving``): each replay its own copies
    records = [copy.copy(r) for r in perc.records]
    t0_ns = perc.t0_ns
    wall_read = perc.wall_read_s

    # ---- the recorded UAV and the real projectile ---------------------------------------
    uav = data.tracks.get("uav")
    if uav is None or len(uav) < 2:
        raise UsageError(f"{Path(log).name}: the uav role has fewer than two poses; "
                         "nothing to replay")
    rec_t = (uav.t_ns - t0_ns) * 1e-9
    rec_p = uav.p.copy()
    recorded = _RecordedPath(rec_t, rec_p)
    proj_t, proj_p, proj_source = projectile_track(data, t0_ns)
    goal = rec_p[-1].copy()

    # ---- 2./3. closed loop ---------------------------------------------------------------
    records.sort(key=lambda r: (r.t_visible_s, r.t_s))
    t_start, t_end = float(rec_t[0]), float(rec_t[-1])

    events: dict[str, float | None] = dict.fromkeys(EVENT_KEYS)
    plans: list[PlanRecord] = []
    sim_t: list[np.ndarray] = []
    sim_p: list[np.ndarray] = []
    sim_v: list[np.ndarray] = []
    model: UavModel | None = None
    t_sim = t_start
    reference: Callable | None = None
    pending: list[tuple[float, Any]] = []  # (t_active, trajectory)
    solve_wall: list[float] = []
    solve_model: list[float] = []
    evals: list[int] = []
    calls = 0
    planner_error: str | None = None
    spent_before = _report(plan_obj)

    busy_until = -np.inf  # solves are sequential: a replan starts when the last one ended
    triggered = False
    t_switch: float | None = None  # when the simulated UAV took over from the recording
    triggers: list[float] = []  # risk-test episode starts
    last_risk = -np.inf  # the last visible output at which the risk test was true
    following: list[Any] = [None]  # the plan the UAV follows (for the recorded risk test)
    merge_s = cfg.scoring.trigger_merge_s

    def note_risk(tv: float) -> None:
        nonlocal last_risk
        if tv - last_risk >= merge_s:
            triggers.append(tv)
        last_risk = tv

    def advance(t_to: float) -> None:
        """Simulate from t_sim to t_to, switching plans when they become active.

        Until the first plan is active the UAV is its recording (a planner that never
        returns a plan, like ``hover``, flies exactly the recorded path).
        """
        nonlocal t_sim, reference, model, t_switch
        if model is None:
            if not pending or pending[0][0] > t_to:
                return
            t_switch = t_sim = pending[0][0]
            p, v, a = recorded.state(t_switch)
            model = UavModel(p.copy(), v.copy(), a.copy(), cfg.sim)
        while True:
            while pending and pending[0][0] <= t_sim + 1e-12:
                following[0] = pending.pop(0)[1]
                reference = _PlanReference(following[0])
                if events["plan_start"] is None:
                    events["plan_start"] = t_sim
            if t_sim >= t_to - 1e-12:
                return
            nxt = min(t_to, pending[0][0]) if pending else t_to
            ref = reference or recorded.state
            ts, P, V = model.run(t_sim, nxt, ref, cfg.sim.sim_dt_s)
            if len(ts):
                sim_t.append(ts)
                sim_p.append(P)
                sim_v.append(V)
            t_sim = nxt

    for r in records:
        tv = r.t_visible_s
        if tv > t_end:
            break
        if tv < t_start:
            sysm.observe(r)
            continue
        advance(tv)
        sysm.observe(r)
        if events["projectile_first_detected"] is None and r.tracks:
            events["projectile_first_detected"] = tv
        if events["first_keypoint"] is None and any(v.any() for _i, _j, v in r.joints):
            events["first_keypoint"] = tv
        if events["throw_detected"] is None and r.new_candidates:
            events["throw_detected"] = tv
        r.surviving = sysm.surviving(tv)
        if not triggered:  # still on the recorded path: risk test (§III-B-1)
            p_now = recorded.position(np.array([tv]))[0]
            look = cfg.sim.recorded_lookahead_s

            def ahead(ts: np.ndarray, tv: float = tv, look: float = look) -> np.ndarray:
                return recorded.position(np.clip(ts, tv, tv + look))

            if not sysm.at_risk(tv, p_now, ahead):
                continue
            triggered = True
            events["risk_detected"] = tv
            note_risk(tv)
        else:  # recorded only: does the risk test fire again on what the UAV now flies?
            _record_risk(tv, model, recorded, following[0], cfg, sysm.at_risk, note_risk)
        if tv < busy_until:
            continue  # the planner is still solving the previous replan (one at a time)
        if model is not None:
            state = UavState(tv, model.p.copy(), model.v.copy(), model.a.copy())
        else:
            state = UavState(tv, *(x.copy() for x in recorded.state(tv)))
        w0 = time.perf_counter()
        try:
            traj = plan_obj.plan(tv, state, sysm.threats(), goal.copy())
        except Exception as exc:  # noqa: BLE001 - a plugin planner may raise anything
            planner_error = f"planner {planner!r} raised {type(exc).__name__}: {exc}"
            break
        wall_ms = (time.perf_counter() - w0) * 1e3
        spent_now = _report(plan_obj)
        spent = spent_now.minus(spent_before)
        spent_before = spent_now
        n_ev = int(spent.evaluations or 0)
        if spent.solves > 0 or spent.evaluations is None:
            calls += max(spent.solves, 1)
            evals.append(n_ev)
            solve_wall.append(wall_ms)
            solve_model.append(latency.solve_model_ms(spent, wall_ms))
        lat_ms = latency.plan_ms(spent, wall_ms)
        busy_until = tv + lat_ms * 1e-3
        if traj is None:
            plans.append(PlanRecord(tv, tv, np.zeros(0), np.zeros((0, 3)), lat_ms, n_ev, False))
            continue
        t_act = busy_until
        pending.append((t_act, traj))
        pending.sort(key=lambda x: x[0])
        st, sp = _sample_plan(traj)
        plans.append(PlanRecord(tv, t_act, st, sp, lat_ms, n_ev, True))
    if planner_error is None:
        advance(t_end)

    # ---- 4. the flown trajectory -----------------------------------------------------------
    if t_switch is not None and sim_t:
        keep = rec_t < t_switch
        flown_t = np.concatenate([rec_t[keep], [t_switch], np.concatenate(sim_t)])
        flown_p = np.concatenate([rec_p[keep], recorded.position(np.array([t_switch])),
                                  np.concatenate(sim_p)])
        flown_v = np.concatenate([recorded.v[keep], recorded.state(t_switch)[1][None],
                                  np.concatenate(sim_v)])
    else:
        flown_t, flown_p, flown_v = rec_t.copy(), rec_p.copy(), recorded.v.copy()
    sc = score(flown_t, flown_p, proj_t, proj_p, cfg.scoring.collision_distance_m,
               cfg.scoring.max_track_gap_s)
    dist_t, dist = uav_projectile_distance(flown_t, flown_p, proj_t, proj_p)
    events["closest_approach"] = sc.t_closest_s if planner_error is None else None
    _truth_events(events, data, t0_ns)

    trace = ReplayTrace(
        trial=trial, planner=planner, t0_ns=t0_ns, sim_t=flown_t, sim_p=flown_p, sim_v=flown_v,
        recorded_t=rec_t, recorded_p=rec_p, projectile_t=proj_t, projectile_p=proj_p,
        distance_t=dist_t, distance=dist, perception=records, plans=plans, events=events,
        ivory=sysm.ivory(),
        safety_radius_m=cfg.threat.safety_radius_m, goal=goal,
        camera_K=data.camera.K if data.camera is not None else None,
        camera_size=(data.camera.width, data.camera.height) if data.camera else None,
        extra={"keypoints": keypoints, "seed": seed, "gravity": cfg.threat.gravity,
               "label": sys_cls.label},
        system=system, log=Path(log).name, log_id=log_identity(Path(log)), seed=seed,
        keypoints=None if sys_cls.tracks_projectile else keypoints,
        measured=latency.measured, wall_clock_latency=latency.used_wall_clock,
        error=planner_error, projectile_source=proj_source, triggers=triggers,
        truth=_truth(data, t0_ns, _scenario(rec)),
        tracks_projectile=bool(sys_cls.tracks_projectile),
        recording={"frames": len(records), "damage": data.stats.get("damage") or None,
                   "duration_s": t_end - t_start,
                   # frames emitted before a late tf_static changed the camera mount
                   "frames_before_final_mount": max(
                       (c["after_frames"] for c in data.stats.get("tf_mount_changes", [])),
                       default=0)},
        stats={"perception_ms": wall_perc, "keypoints_ms": kp_ms, "solve_wall_ms": solve_wall,
               "solve_model_ms": solve_model, "evaluations": evals, "solves": calls,
               "stage_model_ms": stages},
        frames=frames_kept)
    trace.timing = {"trial": trial, "planner": planner,
                    "wall_s": time.perf_counter() - wall0, "read_and_perceive_s": wall_read,
                    "perception_reused": reused,
                    "perception_ms": _percentiles(wall_perc),
                    "solve_ms": _percentiles(solve_wall)}
    return trace


def _report(planner: Any) -> PlannerReport:
    """The planner's compute so far; one without ``report()`` counts nothing (it is then
    charged its measured time, see :mod:`dodgelab.sim.latency`)."""
    rep = getattr(planner, "report", None)
    return rep() if callable(rep) else PlannerReport(0, None, 0.0)


def _record_risk(tv: float, model: UavModel | None, recorded: _RecordedPath, plan: Any,
                 cfg: Config, at_risk: Callable[..., bool],
                 note_risk: Callable[[float], None]) -> None:
    """The risk test on the flown state and the plan being followed (for the record)."""
    look = cfg.sim.recorded_lookahead_s
    p_now = model.p.copy() if model is not None else recorded.position(np.array([tv]))[0]
    if plan is not None:
        lo, hi = getattr(plan, "t0", -np.inf), getattr(plan, "t_end", np.inf)

        def ahead(ts: np.ndarray) -> np.ndarray:
            tc = np.clip(ts, lo, hi)
            return np.asarray(plan.evaluate(tc, 0), float).reshape(len(tc), 3)
    else:
        def ahead(ts: np.ndarray) -> np.ndarray:
            return recorded.position(np.clip(ts, tv, tv + look))
    if at_risk(tv, p_now, ahead):
        note_risk(tv)


def _scenario(rec: Any) -> dict[str, Any] | None:
    try:
        sc = rec.scenario
    except Exception:  # noqa: BLE001 - a reader without metadata: no synthetic truth
        return None
    return sc if isinstance(sc, dict) else None


def _truth(data: RecordingData, t0_ns: int, scenario: dict[str, Any] | None) -> dict[str, Any]:
    """The ground truth scoring may use: release times, the throw motion's onset, whether
    the scenario has no throw at all (synthetic recordings; empty for real ones).

    The onset is the wind-up start of the synthetic thrower: ``t_release − t_accel −
    t_windup`` (the metadata's durations; the unrecorded release jitter, at most 0.3
    t_accel, is taken as its mean 0), moved onto the recording's clock by the release."""
    rel = sorted((r["t_ns"] - t0_ns) * 1e-9 for r in data.gt.releases)
    out: dict[str, Any] = {"releases_s": rel, "onset_s": None, "no_throw": False}
    throws = scenario.get("throws") if scenario is not None else None
    if not isinstance(throws, list):
        return out
    out["no_throw"] = not throws and not rel
    ok = [th for th in throws if isinstance(th, dict)
          and all(isinstance(th.get(k), (int, float))
                  for k in ("t_release_s", "t_windup_s", "t_accel_s"))]
    if ok and rel:
        shift = rel[0] - min(float(th["t_release_s"]) for th in ok)
        out["onset_s"] = min(float(th["t_release_s"]) - float(th["t_accel_s"])
                             - float(th["t_windup_s"]) for th in ok) + shift
    return out


def log_identity(path: Path) -> str:
    """A short content hash of the recording (its files' sizes and first/last MiB): lets a
    report tell a regenerated log from the one a stored result came from."""
    import hashlib

    h = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for f in files:
        size = f.stat().st_size
        h.update(f"{f.name}:{size}".encode())
        with open(f, "rb") as fh:
            h.update(fh.read(1 << 20))
            if size > 2 << 20:
                fh.seek(-(1 << 20), 2)
                h.update(fh.read(1 << 20))
    return h.hexdigest()[:16]


def _t0(rec: Any, frame: RgbdFrame) -> int:
    """The trial's time origin: the recording's first stamp (0 is a valid stamp)."""
    return int(rec.t0_ns) if rec.t0_ns is not None else int(frame.stamp_ns)


def _sample_plan(traj: Any, dt: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    n = max(2, int(np.ceil((traj.t_end - traj.t0) / dt)) + 1)
    ts = np.linspace(traj.t0, traj.t_end, n)
    return ts, np.asarray(traj.evaluate(ts, 0), float).reshape(n, 3)


def projectile_track(data: RecordingData, t0_ns: int) -> tuple[np.ndarray, np.ndarray, str | None]:
    """The real projectile ``(t_s, p, source)``: the mocap ``projectile`` role, else the
    ground-truth topic (in-flight samples), times relative to ``t0_ns``."""
    tr = data.tracks.get("projectile")
    if tr is not None and len(tr) >= 2:
        return (tr.t_ns - t0_ns) * 1e-9, tr.p.copy(), "mocap"
    gt = data.gt
    if len(gt.projectile_t_ns) >= 2:
        m = gt.projectile_in_flight if gt.projectile_in_flight.any() else \
            np.ones(len(gt.projectile_t_ns), bool)
        return (gt.projectile_t_ns[m] - t0_ns) * 1e-9, gt.projectile_p[m], "ground_truth"
    return np.zeros(0), np.zeros((0, 3)), None


def _truth_events(events: dict[str, float | None], data: RecordingData, t0_ns: int) -> None:
    gt = data.gt
    if gt.releases:
        events["release"] = (min(r["t_ns"] for r in gt.releases) - t0_ns) * 1e-9
    # the projectile "appears" when it is in flight and in view (in the hand it is part of
    # the thrower for every detector of flying objects)
    seen = gt.projectile_in_view & gt.projectile_in_flight
    if len(gt.projectile_t_ns) and seen.any():
        events["projectile_first_visible"] = (int(gt.projectile_t_ns[seen][0]) - t0_ns) * 1e-9
