"""Every tunable parameter of dodgelab, with its default and provenance.

Each field is declared with :func:`param`: ``paper`` means the value is stated in
the paper (cite where), ``assumed`` means it is not published and the one-line
reason says why this value. ``dodgelab config --show`` (and ``describe()``) prints
them all. Configs load from TOML (:func:`load_config`); unknown keys and wrong
types are rejected with one clear line.

Sections are owned by the stage that reads them: ``log``, ``perception``,
``threat``, ``planning``, ``sim``, ``scoring``, ``synth``,
``baseline``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dodgelab.errors import ConfigError

PAPER = "paper"
ASSUMED = "assumed"


def param(default: Any, provenance: str, why: str, minimum: float | None = None) -> Any:
    """Declare a config field with its default, provenance (``paper``/``assumed``) and reason.

    ``minimum`` (exclusive when 0 is given for a float) bounds what a config may set.
    """
    if provenance not in (PAPER, ASSUMED):
        raise ValueError(f"provenance must be 'paper' or 'assumed', not {provenance!r}")
    meta = {"provenance": provenance, "why": why, "minimum": minimum}
    if isinstance(default, (list, dict, tuple)):
        return field(default_factory=lambda d=default: type(d)(d), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass
class LogConfig:
    """Reading recordings (``dodgelab/log``)."""

    pair_tolerance_ms: float = param(
        5.0, ASSUMED, "colour and aligned depth share the hardware stamp; 5 ms absorbs rounding")
    pose_max_gap_ms: float = param(
        100.0, ASSUMED, "a mocap gap longer than 10 samples at 100 Hz is a dropout, not motion")
    keypoint_tolerance_ms: float = param(
        5.0, ASSUMED, "recorded keypoints carry the stamp of the image they were computed on")
    tf_static_wait_ms: float = param(
        2000.0, ASSUMED, "frames wait up to this long (log time) for the tf_static messages "
        "the bag counts: static publishers start with the recording, not before the camera",
        minimum=0)
    mocap_offset_ms: float = param(
        0.0, ASSUMED, "added to mocap stamps; no correction unless measured (info prints a hint)")
    mocap_up_axis: str = param(
        "z", ASSUMED, "the mocap world's up axis: 'z' (Vicon, Nokov, OptiTrack streaming Z up; "
        "dodgelab's world) or 'y' (OptiTrack Motive's default, right-handed Y up), turned to "
        "Z up on read: (x, y, z) -> (x, -z, y), a +90 deg turn about x")
    typestore: str = param(
        "ros2_humble", ASSUMED, "fallback for types a bag does not embed; Humble = Jazzy here")
    topics: dict = param(
        {}, ASSUMED, "role -> topic overrides; empty means auto-detect")
    camera_max_gap_ms: float = param(
        200.0, ASSUMED, "6 frames at 30 Hz: a longer camera gap can hide a whole wind-up "
        "(~0.3 s); info reports it", minimum=0)
    camera_mount: dict = param(
        {}, ASSUMED, "the camera mount for bags without /tf_static: {parent, child, translation "
        "[m], quaternion [x,y,z,w]}; empty means the bag's /tf_static gives it")


@dataclass
class PerceptionConfig:
    """PAPT (§III-A)."""

    keypoint_min_score: float = param(
        0.3, ASSUMED, "RTMPose SimCC scores are not probabilities; 0.3 is rtmlib's usual cut")
    keypoint_min_joints: int = param(
        3, ASSUMED, "a person is reported (and boxed next frame) with >= 3 confident joints")
    keypoint_box_expansion: float = param(
        1.25, ASSUMED, "rtmlib PoseTracker grows the previous keypoints' box by 1.25 to crop")
    det_score_thr: float = param(
        0.3, ASSUMED, "rtmlib keeps YOLOX person boxes with score > 0.3")
    det_nms_iou: float = param(
        0.45, ASSUMED, "rtmlib's YOLOX NMS IoU for detector exports without NMS")
    track_iou_min: float = param(
        0.3, ASSUMED, "at 30 Hz a person's box overlaps its previous one by far more than 0.3")
    person_dedup_iou: float = param(
        0.6, ASSUMED, "two crops converging on one person give keypoint boxes with IoU > 0.6")
    depth_window_px: int = param(
        7, ASSUMED, "a 7x7 window covers a wrist (~5 cm) at 4 m with fx=380 (about 5 px)",
        minimum=1)
    depth_mad_k: float = param(
        3.0, ASSUMED, "median +- 3 MAD removes background/foreground mixing at the limb edge")
    depth_min_valid_fraction: float = param(
        0.25, ASSUMED, "fewer than a quarter valid pixels after rejection is unreliable (§III-A-1)")
    depth_mad_floor_m: float = param(
        0.01, ASSUMED, "MAD floor: 1 mm quantised flat patches give MAD=0 and would reject all")
    depth_temporal_max_rejects: int = param(
        2, ASSUMED, "after 2 consecutive jumps the new depth is the new level (no lock-out)")
    depth_temporal_max_jump_m: float = param(
        0.5, ASSUMED, "a wrist moves < 15 m/s, so < 0.5 m between 30 Hz frames (§III-A-1)")
    depth_near_gap_m: float = param(
        0.15, ASSUMED, "a window split by a depth gap > 15 cm is a limb edge: keep the near "
        "mode (the body, not the wall behind it); 0 = off")
    depth_near_min_fraction: float = param(
        0.2, ASSUMED, "the near mode must hold >= 20 % of the valid window pixels (a wrist "
        "~5 px wide in a 7 px window at 4 m)")
    depth_layer_gap_m: float = param(
        0.05, ASSUMED, "a window split by a 5-15 cm depth gap with both sides >= the near "
        "fraction holds two body layers (a hand over the wrist): keep the one the joint's "
        "track predicts; 0 = off (the median, which jumps once the hand covers half)")
    depth_temporal_rate_mps: float = param(
        5.0, ASSUMED, "the temporal gate's threshold grows 5 m/s x time since the last valid "
        "depth: a wrist moves towards the camera slower than that outside the throw", minimum=0)
    depth_min_m: float = param(0.3, ASSUMED, "below D455 min-Z (~0.5 m) depth is not returned")
    depth_max_m: float = param(10.0, ASSUMED, "beyond ~10 m the D455 returns no depth")
    spline_window_n: int = param(
        10, ASSUMED, "N recent valid frames (§III-A-2): 0.33 s at 30 Hz covers the throw phase. "
        "Tuning seeds: uad dodged 14/30 (N = 10) vs 12/30 (N = 15) on ablation30 seed 2, "
        "though N = 15 tracks the slow wrist better (tracking seed 11: 0.57 vs 0.73 m/s)",
        minimum=4)
    spline_min_n: int = param(
        6, ASSUMED, "fewest valid frames to fit: 4 make a cubic interpolant, 6 leave 2 dof")
    track_max_gap_s: float = param(
        0.3, ASSUMED, "a joint unseen this long restarts its history (person left / re-entered)")
    gate_floor_m: float = param(
        0.2, ASSUMED, "3D gate: ~3 sigma of a lifted wrist at 6 m (depth sigma ~6 cm) + wrist size")
    gate_speed_mps: float = param(
        18.0, ASSUMED, "3D gate: 1.5x the fastest wrist of the paper's throws (ball <= 13.3 m/s)")
    other_hand_ratio: float = param(
        0.5, ASSUMED, "a wrist point, the other wrist unseen, at less than this fraction of "
        "its distance from its own predicted place from the other wrist's last point is the "
        "other hand (a detector's left/right swap): the same half as the two-wrist unswap; "
        "0 = off")
    spline_smoothing: float = param(
        1.0, ASSUMED, "'empirically selected' (§III-A-2); scaled by N*sigma^2, see papt.py")
    spline_penalty: str = param(
        "jumps", ASSUMED, "smoothing criterion of the cubic spline (the paper names none): "
        "'jumps' = FITPACK (squared third-derivative jumps at the knots), 'jerk' = the "
        "integral of the squared third derivative. On the tracking tuning seed 11 jerk gave "
        "0.46 m/s newest-instant velocity RMSE (N = 10) vs 0.57 (jumps, N = 15), but it sees "
        "an analytic throw only after its release (tests/test_papt.py): jumps kept")
    spline_sigma_m: float = param(
        0.05, ASSUMED, "expected 3D keypoint noise used to scale the smoothing factor: set on "
        "the tracking tuning seed 11 (0.03 gave 0.58 m/s velocity RMSE at N = 8, 0.05 0.50)")
    theta_a: float = param(
        30.0, ASSUMED, "release acceleration threshold (m/s^2); wind-up/throw arm "
        "accelerates >3 g. Tuning seeds only, criterion as alpha: in the re-calibrated world "
        "20 dodged 105 vs 102 of 138 (alpha 1, 3 / 0, p = 0.25) and 113 vs 111 (alpha 2, "
        "2 / 0, p = 0.5), no idle at risk: no significant gain, 30 stays")
    candidate_grid_ms: float = param(
        5.0, ASSUMED, "fine grid for t_L inside the spline window (not only frame stamps)",
        minimum=0)
    candidate_recent_s: float = param(
        0.1, ASSUMED, "t_L is searched only in the most recent part of the window (new evidence)")
    velocity_gain: float = param(
        1.0, PAPER, "eq. 2: v_pro(0) = v_key(t_L), the wrist velocity as is. Another value "
        "is a deviation from the paper (README, Deviations)")
    floor_z_m: float = param(0.0, ASSUMED, "world floor height (mocap Z up, floor at 0)")
    prediction_horizon_s: float = param(
        2.0, ASSUMED, "a throw from 6 m at >3 m/s arrives within 2 s", minimum=0)
    gravity: float = param(
        9.81, ASSUMED, "standard gravity; eq. 2 writes g = [0, 0, -g] without a value")


@dataclass
class ThreatConfig:
    """Ivory uncertainty and risk test (§III-B-1)."""

    alpha: float = param(
        2.0, ASSUMED, "R(t) quadratic term, m/s^2 (not published). Tuning seeds only "
        "(ablation30 + robustness3 seed 2: 138 throws; 15 idle, 15 feints), criterion the "
        "most uad dodges with no idle trial at risk. Re-checked in the re-calibrated world "
        "(README): alpha 1/2/3 dodged 102/111/113 with 0/0/1 idle at risk (alpha 2: 10 / 1, "
        "p = 0.012) -> 2.0 (the previous world had picked 1.0)")
    beta: float = param(
        1.0, ASSUMED, "R(t) linear term, m/s (not published). Calibrated on tuning seeds "
        "only, criterion the most uad dodges with no idle trial put at risk: on the "
        "calibrated world with correlated sensor errors, beta 1/1.5/2/3 (theta_a 30) put "
        "0/1/1/1 of 15 idle trials at risk, beta 1/2/3 dodged 93/106/113 of 138 throws "
        "(ablation30 + robustness3 seed 2) -> 1.0")
    gamma: float = param(
        0.3, ASSUMED, "R(t) constant term, m (not published). Same tuning and criterion: at "
        "alpha 1, gamma 0.1/0.2/0.3/0.4 dodged 100/101/104/105 of 138 with 0/0/0/1 idle "
        "trials at risk -> 0.3")
    safety_radius_m: float = param(
        0.25, ASSUMED, "R_s: half the 240 mm frame diagonal plus margin (§IV-A platform)")
    risk_check_dt_s: float = param(
        0.005, ASSUMED, "risk-test sampling step: a 6 m/s ball moves 3 cm between samples",
        minimum=0)
    gravity: float = param(
        9.81, ASSUMED, "standard gravity in eq. 2 (the paper gives no value): the ballistic "
        "model of every candidate")


@dataclass
class PlanningConfig:
    """UAD trajectory optimisation (§III-B-2, eq. 6)."""

    w_s: float = param(10.0, PAPER, "omega_s, eq. 6")
    w_o: float = param(
        10.0, PAPER, "omega_o, eq. 6 (paper); the chi_o scale inside its penalty is assumed")
    w_f: float = param(
        10.0, PAPER, "omega_f, eq. 6 (paper); the chi_f scale inside its penalty is assumed")
    w_t: float = param(0.5, PAPER, "omega_t, eq. 6")
    w_d: float = param(
        20.0, PAPER, "omega_d, eq. 6 (paper); the chi_d scale inside its penalty is assumed")
    w_v: float = param(
        5.8, PAPER, "omega_v, eq. 6 (paper); the chi_v scale inside its penalty is assumed")
    horizon_s: float = param(
        4.0, PAPER, "T = 4.0 is printed with eq. 6 (paper); reading it as the plan's "
        "duration bound (J_c, planning/uad.py) is assumed: the paper does not define T",
        minimum=0)
    pieces: int = param(5, ASSUMED, "M: enough freedom for a lateral dodge and return", minimum=1)
    samples_per_piece: int = param(16, ASSUMED, "K: GCOPTER's IntegralIntervs default", minimum=2)
    v_max: float = param(3.0, ASSUMED, "speed limit of a 1.35 kg racer-class quadrotor", minimum=0)
    a_max: float = param(
        8.0, ASSUMED, "about 0.8 g lateral, within a 1.35 kg quad's thrust margin",
        minimum=0)
    obstacle_clearance_m: float = param(0.3, ASSUMED, "static obstacle clearance for J_o")
    epsilon: float = param(1e-3, ASSUMED, "eps in eq. 10 for numerical stability")
    smoothing_mu: float = param(1e-2, ASSUMED, "GCOPTER SmoothingEps for the smoothed L1")
    lbfgs_memory: int = param(16, ASSUMED, "enough curvature pairs for ~20 variables", minimum=1)
    lbfgs_max_iterations: int = param(
        20, ASSUMED, "cold solve cap (~40 evaluations); more only if the plan fails the risk test")
    lbfgs_delta: float = param(1e-5, ASSUMED, "GCOPTER RelCostTol")
    lbfgs_past: int = param(3, ASSUMED, "GCOPTER past")
    lbfgs_warm_max_iterations: int = param(
        6, ASSUMED, "warm replan cap (~15 evaluations): each replan refines the last one")
    lbfgs_retry_max_iterations: int = param(
        20, ASSUMED, "cap of the cold retry of a warm replan that cuts an envelope (0: no "
        "retry): the cold cap; 6 lost 4/336 more dodges on a grid tuning subset (seed 2)",
        minimum=0)
    retry_margin_drop_m: float = param(
        0.05, ASSUMED, "the cold retry runs only when the warm replan's risk margin is this "
        "much worse than its parent plan's: a new threat, not the same one a step later "
        "(grid tuning subset, seed 2: 264 vs 267/336 dodges with 2.2x fewer evaluations)",
        minimum=0)
    retry_every_failing_replan: bool = param(
        False, ASSUMED, "True: the cold retry runs after every warm replan that fails the "
        "risk test, whatever its parent's margin (retry_margin_drop_m ignored)")
    lbfgs_extra_iterations: int = param(
        0, ASSUMED, "more iterations when a capped solve still cuts an envelope: 60 dodged "
        "271 vs 264/336 on a grid tuning subset (seed 2; 10 gained, 3 lost, sign test p = "
        "0.09) for 4.3x the evaluations, so none; the next replan refines", minimum=0)
    lbfgs_interpolate: bool = param(
        True, ASSUMED, "line search: safeguarded quadratic step in the bracket, not its middle")
    chi_f: float = param(1e4, ASSUMED, "penalty scale inside J_f (and J_c): GCOPTER chi = 1e4")
    chi_o: float = param(1e4, ASSUMED, "penalty scale inside J_o: GCOPTER chi = 1e4")
    chi_d: float = param(
        1e6, ASSUMED, "penalty scale inside J_d: eq. 8 overlap of ~1 cm outweighs a hard dodge")
    clearance_margin_m: float = param(
        0.05, ASSUMED, "added to R_s inside J_d: absorbs the soft penalty's residual overlap")
    sample_gap_factor: float = param(
        0.5, ASSUMED, "J_d grows R by half the separation change between samples (0: eq. 8)")
    chi_v: float = param(1.0, ASSUMED, "penalty scale inside J_v: eq. 10 as written")
    escape_margin: float = param(
        0.1, ASSUMED, "cold start: escape to 0.1 m beyond every grown envelope")
    min_height_m: float = param(0.3, ASSUMED, "cold start never escapes below this height")
    obstacles: list = param(
        [], ASSUMED, "static obstacles for J_o: tables {type=sphere|box, center, radius, lo, hi}")


@dataclass
class SimConfig:
    """Closed-loop replay (``dodgelab/sim``)."""

    uav_v_max: float = param(3.0, ASSUMED, "same as the planner's limit", minimum=0)
    uav_a_max: float = param(
        10.0, ASSUMED, "slightly above the planner's limit: tracking headroom",
        minimum=0)
    uav_lag_s: float = param(0.08, ASSUMED, "first-order attitude/thrust response of a small quad")
    sim_dt_s: float = param(0.005, ASSUMED, "200 Hz integration, above mocap rate", minimum=0)
    latency_keypoints_ms: float = param(
        20.0, ASSUMED, "RTMPose share of the paper's 26.4 ms perception (§IV-B-2)")
    latency_papt_ms: float = param(6.4, ASSUMED, "the rest of the 26.4 ms perception latency")
    latency_ball_ms: float = param(
        29.0, PAPER, "baseline time cost per frame, Lu et al. GPU (Table II; 320 on CPU)")
    latency_plan_ms: float = param(
        2.0, ASSUMED, "fixed part of a replan (setup, sampling) in the latency model")
    latency_plan_per_eval_ms: float = param(
        0.15, ASSUMED, "per cost evaluation of a compiled planner (GCOPTER solves comparable "
        "problems in ms); this Python one measures ~0.4 ms (bench uad_replan_*), which "
        "--latency measured uses")
    latency: str = param(
        "model", ASSUMED, "'model' (deterministic, from the costs above) or 'measured'")
    latency_wall_scale: float = param(
        0.33, ASSUMED, "a planner that counts no cost evaluations pays its measured time x "
        "this: the latency model's reference is a compiled planner (0.15 ms per evaluation) "
        "where this Python one measures ~0.45 ms", minimum=0)
    recorded_lookahead_s: float = param(
        1.0, ASSUMED, "before the trigger the UAV's plan is its recorded path this far ahead")


@dataclass
class ScoringConfig:
    """Scoring a dodge (§IV-C)."""

    collision_distance_m: float = param(
        0.4, PAPER, "a collision is d_min < 0.4 m (§IV-C)",
        minimum=0)
    max_track_gap_s: float = param(
        0.05, ASSUMED, "a longer sampling gap of the UAV or projectile track at the closest "
        "approach flags the score: 6 samples at 120 Hz, 0.5 m of a 10 m/s ball",
        minimum=0)
    # ---- scorability, triggers, false alarms, failure classes ----------------------------
    release_speed_mps: float = param(
        2.0, ASSUMED, "release rule for mocap: a ball held or carried slowly is not thrown; "
        "the slowest synthetic release is ~3.5 m/s", minimum=0)
    release_window_s: float = param(
        0.1, ASSUMED, "release rule: the track must be ballistic for this long (12 samples at "
        "120 Hz; short enough for a track lost 0.2 s after release)", minimum=0)
    release_fit_m: float = param(
        0.02, ASSUMED, "release rule: RMS residual of the free-fall fit over the window; mocap "
        "noise is ~1 mm, a hand swinging at 5 m/s deviates by centimetres", minimum=0)
    release_accel_mps2: float = param(
        5.0, ASSUMED, "release rule: the fitted acceleration must be within this of g; air "
        "drag on a 15 m/s tennis ball is ~4.5 m/s^2, an arm's swing is 10-50 m/s^2",
        minimum=0)
    receding_m: float = param(
        0.05, ASSUMED, "the closest approach is covered once the UAV-projectile distance has "
        "grown this much past its minimum (10x mocap noise)", minimum=0)
    floor_z_m: float = param(
        0.15, ASSUMED, "a projectile track ending below this height (world z, floor at 0) "
        "ended on the floor: a tennis ball's diameter plus mocap marker offset", minimum=None)
    trigger_merge_s: float = param(
        0.5, ASSUMED, "risk-test triggers closer than this are one episode (a dodge's replans "
        "flicker the test on and off)", minimum=0)
    false_alarm_window_s: float = param(
        1.5, ASSUMED, "a trigger with no release within this much after it is a false alarm: "
        "longer than the longest synthetic throw motion before release (hidden wind-up "
        "1.04 s + acceleration 0.25 s)", minimum=0)
    true_detection_m: float = param(
        0.3, ASSUMED, "a baseline ball track within this of the mocap projectile is a true "
        "detection: the 3D-SORT gate scale at 3-6 m (depth noise of a few cm per metre)",
        minimum=0)


@dataclass
class SynthConfig:
    """Synthetic recordings (``dodgelab/synth``); see ``shared/design/synthetic-world.md``."""

    camera_rate_hz: float = param(30.0, ASSUMED, "D455 colour/depth default rate", minimum=0)
    mocap_rate_hz: float = param(
        120.0, ASSUMED, "within the 100-240 Hz of typical mocap",
        minimum=0)
    width: int = param(640, ASSUMED, "D455 640x480 mode")
    height: int = param(480, ASSUMED, "D455 640x480 mode")
    fx: float = param(379.5, ASSUMED, "typical D455 640x480 colour intrinsics (rs-enumerate dump)")
    fy: float = param(379.2, ASSUMED, "typical D455 640x480 colour intrinsics")
    cx: float = param(319.9, ASSUMED, "typical D455 640x480 colour intrinsics")
    cy: float = param(242.0, ASSUMED, "typical D455 640x480 colour intrinsics")
    depth_baseline_m: float = param(0.095, ASSUMED, "D455 stereo baseline, 95 mm (datasheet)")
    depth_subpixel: float = param(0.08, ASSUMED, "Intel tuning white paper subpixel s")
    depth_disparity_steps: int = param(
        32, ASSUMED, "D4xx disparity output resolution 1/32 px: gives the far-range terracing")
    depth_noise_cell_px: int = param(
        32, ASSUMED, "stereo noise is correlated over the matching window + spatial filter; "
        "set with depth_noise_static_frac on the tracking tuning seeds 11-18 (README: the "
        "lowest pooled newest-instant velocity RMSE with the mean position RMSE within "
        "+-15 % of the paper's; 24 px gave +17 %)")
    depth_noise_static_frac: float = param(
        0.95, ASSUMED, "share of the stereo noise variance frozen in image coordinates for a "
        "recording (the projector's dots are rigid with the imagers, so a surface at the same "
        "pixel and depth repeats its matching error; Intel reports spatial and temporal noise "
        "apart); in [0, 1], at most 0.95 (a D455 has temporal noise). Set with the cell size "
        "on the tracking tuning seeds 11-18 (README: 0.9 gave 0.313 m/s pooled, 0.95 0.279)")
    depth_min_m: float = param(0.52, ASSUMED, "D455 min-Z (~0.52 m, datasheet)")
    depth_max_m: float = param(10.0, ASSUMED, "beyond ~10 m the D455 returns no depth")
    camera_transport_ms: float = param(
        4.0, ASSUMED, "USB transfer + driver: log_time trails the hardware stamp by a few ms")
    mocap_noise_m: float = param(0.0003, ASSUMED, "sub-millimetre marker noise of a mocap system")
    mocap_dropout: float = param(0.004, ASSUMED, "occasional single-sample marker dropouts")
    mocap_clock_offset_max_ms: float = param(
        5.0, ASSUMED, "small constant mocap-to-camera clock offset, drawn in +-5 ms per trial")
    wrist_marker_offset_m: list = param(
        [0.048, -0.014, 0.016], ASSUMED, "marker fixture on the back of the hand: 4.8 cm "
        "distal, 1.6 cm dorsal of the wrist joint; set on the tracking tuning seed 11 to the "
        "paper's mean errors (x, y < 1 cm, z ~2 cm, §IV-B)")
    keypoint_latency_ms: float = param(
        20.0, ASSUMED, "RTMPose share of the paper's 26.4 ms perception latency (§IV-B-2)")
    keypoint_latency_sd_ms: float = param(3.0, ASSUMED, "CPU inference time varies by a few ms")
    keypoint_oks_scale: float = param(
        0.1, ASSUMED, "detector error SD / COCO annotator SD per joint (wrist 0.062 x object "
        "scale, COCO OKS sigmas): 0.1 = mean OKS 0.998 of a visible joint. Set on the tracking "
        "tuning seed 11 towards the paper's position RMSE (README: 0.25 gives 0.049 m)",
        minimum=0)
    keypoint_error_corr_s: float = param(
        0.3, ASSUMED, "correlation time of the detector's localisation error (AR(1) per "
        "joint, with the place along the blur smear): a per-frame network sees nearly the "
        "same crop in consecutive frames and repeats much of its error; 0 = fresh each frame. "
        "Set on the tracking tuning seed 11 (README: 0.1 s left 0.15 m/s per image axis)")
    keypoint_blur_score_px: float = param(
        12.0, ASSUMED, "score halves when a joint smears over 12 px in one exposure (a blurred "
        "wrist is a low-confidence heatmap peak)", minimum=0)
    exposure_ms: list = param(
        [4.0, 16.0], ASSUMED, "colour exposure drawn per trial (auto-exposure indoors); dim "
        "light doubles it, capped at the 33 ms frame time at 30 Hz; spot/overexposed halve it")
    keypoint_occluded_score: list = param(
        [0.05, 0.3], ASSUMED, "score of a joint the z-buffer hides (body, obstacle, or the "
        "wrist behind its own hand), uniform in [lo, hi): below rtmlib's 0.3 cut, which is "
        "there to drop unseen joints. Set on the tracking tuning seed 11 (README: the old "
        "[0.1, 0.35] passed 20 % of them, RMSE 0.048 m)")
    keypoint_miss_rate: float = param(0.01, ASSUMED, "frames where the person is not detected")
    keypoint_swap_rate: float = param(0.004, ASSUMED, "rare left/right confusions of a detector")
    jpeg_quality: int = param(80, ASSUMED, "image_transport default is 80 (compressed transport)")
    png_level: int = param(1, ASSUMED, "compressedDepth png_level default is 1 (fast)")
    throw_hand_length_frac: float = param(
        0.108, ASSUMED, "hand length / stature (Winter 2009, Biomechanics and Motor Control "
        "of Human Movement, Table 4.1, after Drillis & Contini 1966)", minimum=0)
    throw_grip_frac: list = param(
        [0.55, 0.8], ASSUMED, "ball centre from the wrist, fraction of hand length, drawn per "
        "throw: held in the fingers, beyond the hand's centre of mass at 0.506 (Winter 2009)")
    throw_hand_share: list = param(
        [0.05, 0.25], ASSUMED, "share of the ball's speed from the hand turning about the "
        "wrist, drawn per thrower: shoulder internal rotation and elbow extension explain 67 % "
        "of release speed (van den Tillaar & Ettema 2004, J Sports Sci Med 3:211); the wrist "
        "takes part of the rest (trunk, wrist, fingers)")
    throw_wrist_ext_deg: list = param(
        [0.0, 40.0], ASSUMED, "hand extension against the motion at release, drawn per throw: "
        "the wrist flexes through the release in overarm throws (Hore, Watts & Tweed 1996, "
        "J Neurophysiol 75:1013, search-coil recordings); the range is assumed")
    throw_hand_tilt_sd_deg: float = param(
        15.0, ASSUMED, "SD of the wrist-flexion axis out of the throwing plane (forearm "
        "pronation, radial/ulnar deviation at release); not measured, assumed")
    throw_finger_snap_mps: list = param(
        [0.0, 0.3], ASSUMED, "speed the fingers' roll-off adds along the hand's motion: small "
        "(the ball rolls off the fingertips: Hore et al., 'Control of finger grip forces in "
        "overarm throws made by skilled throwers'); assumed")
    throw_release_offset_ms: list = param(
        [-10.0, 15.0], ASSUMED, "mean release minus peak wrist speed, drawn per thrower: "
        "proximal-to-distal sequencing puts release near the distal peaks (Putnam 1993, "
        "J Biomech 26 S1:125); a run-up throw released before peak wrist velocity")
    throw_release_sd_ms: float = param(
        10.0, ASSUMED, "per-throw SD of that timing: recreational throwers time the release to "
        "about 10 ms (Hore, Watts & Tweed 1996, J Neurophysiol 75:1013)", minimum=0)
    throw_aim_sd_deg: list = param(
        [1.0, 2.5], ASSUMED, "per-thrower SD of the launch direction (two angles), drawn per "
        "thrower; x1.5 with the non-dominant hand. Assumed for recreational throwers at 3-6 m")
    throw_speed_sd: float = param(
        0.03, ASSUMED, "per-throw relative SD of the release speed about the intended one")
    png_deflate: str = param(
        "isal", ASSUMED, "depth PNG deflate: 'isal' (Up filter + ISA-L, ~4x faster than "
        "libpng, ~3 % larger here) or 'zlib' (libpng RLE: smaller on coarse terraced depth)")


@dataclass
class BaselineConfig:
    """The Lu et al. 2022 baseline: ball perception and the ``lu2022`` planner.

    Reimplemented from the published description; detector replaced by a
    colour-and-shape detector (``shared/reference/baseline-and-peers.md``). "Public
    code" = arclab-hku/fast-dodging (``sort_ros``, ``yolo_fastest_ros``). The UAV limits,
    smoothness/time/feasibility weights and optimiser settings are shared with UAD
    (``[planning]``), so the two planners differ only in their threat model.
    """

    ball_model: str = param(
        "", ASSUMED, "ONNX ball detector (--ball-model); empty = the colour-and-shape detector")
    ball_diameter_m: float = param(0.067, ASSUMED, "ITF tennis ball, 65.4-68.6 mm")
    hsv_h_lo: int = param(
        22, ASSUMED, "OpenCV hue (0-180) of optic yellow ~70 deg is ~35; margin for white balance")
    hsv_h_hi: int = param(48, ASSUMED, "upper hue of tennis-ball yellow-green with margin")
    hsv_s_min: int = param(
        100, ASSUMED, "seed saturation: felt S ~ 200 up close, ~100 at 5 m after JPEG chroma blur")
    hsv_s_weak: int = param(
        55, ASSUMED, "a seeded blob grows (<= 2 px) down to this S: the chroma-blurred rim")
    hsv_v_min: int = param(45, ASSUMED, "keeps the shaded half of the ball in dim light")
    hsv_v_seed: int = param(
        90, ASSUMED, "a seed is on the lit side; dark pixels have noisy, high S (S ~ noise / V)")
    min_radius_px: float = param(
        1.2, ASSUMED, "a 67 mm ball at 10 m with fx=380 is 1.3 px in radius: below that, no shape")
    max_radius_px: float = param(150.0, ASSUMED, "the ball 8.5 cm from the lens; larger is not it")
    min_fill: float = param(
        0.45, ASSUMED, "blob area / enclosing circle area: a disc gives ~0.8, limbs and edges less")
    max_aspect: float = param(2.0, ASSUMED, "bounding-box aspect of a (partly shaded) disc")
    min_s_contrast: float = param(
        35.0, ASSUMED, "blob mean S over its surround's median S: a far ball ~50, shirt noise ~15")
    min_h_contrast: float = param(
        25.0, ASSUMED, "or hue 25 (50 deg) from a coloured surround's: a ball on a magenta wall "
        "(S ~75 both) stands out by hue alone")
    size_ratio_max: float = param(
        2.0, ASSUMED, "blob radius within x2 of fx*r/Z at the box depth (rejects shirts, walls)")
    colour_min_score: float = param(
        0.5, ASSUMED, "confidence of the colour detector (fill and roundness) to report a box")
    det_conf: float = param(
        0.89, PAPER, "Lu et al. 2022 public code: Yolo-FastestV2 confThresh (ONNX path)")
    det_nms_iou: float = param(0.25, PAPER, "Lu et al. 2022 public code: nmsThresh")
    det_input_size: int = param(
        672, PAPER, "Lu et al. 2022 public code: detector input_size (ONNX letterbox)")
    det_class: int = param(0, PAPER, "Lu et al. 2022 public code: one class, sports_ball")
    depth_min_m: float = param(0.0, PAPER, "Lu et al. 2022 public code: depth 0 < d < 1e4 mm")
    depth_max_m: float = param(10.0, PAPER, "Lu et al. 2022 public code: depth 0 < d < 1e4 mm")
    depth_box_fraction: float = param(
        0.5, PAPER, "Lu et al. 2022 public code: min depth over the central 50 % of the box")
    pose_dt_s: float = param(
        0.0, ASSUMED, "age of frame.T_world_cam vs the detection stamp for -v*dt; the reader "
        "interpolates the pose at the image stamp, so 0")
    kf_dt_s: float = param(1.0 / 30.0, PAPER, "Lu et al. 2022 public code: fixed KF dt")
    kf_q: float = param(10.0, PAPER, "Lu et al. 2022 public code: processNoiseCov = 10 I")
    kf_r: float = param(1.0, PAPER, "Lu et al. 2022 public code: measurementNoiseCov = 1 I")
    kf_p0: float = param(5000.0, PAPER, "Lu et al. 2022 public code: errorCovPost = 5000 I")
    kf_length_unit_m: float = param(
        0.001, PAPER, "Lu et al. 2022 public code: positions in mm, so Q, R, P0 are in mm^2")
    w_iou: float = param(0.9, PAPER, "Lu et al. 2022 public code: cost 0.9 (1 - IoU) + ...")
    w_hist: float = param(0.2, PAPER, "Lu et al. 2022 public code: ... + 0.2 HSV Bhattacharyya")
    hist_h_bins: int = param(50, PAPER, "Lu et al. 2022 public code: 50 hue bins")
    hist_s_bins: int = param(60, PAPER, "Lu et al. 2022 public code: 60 saturation bins")
    match_threshold: float = param(
        0.15, PAPER, "Lu et al. 2022 public code: a match needs 1 - cost >= 0.15")
    max_age: int = param(2, PAPER, "Lu et al. 2022 public code: maxAge")
    min_hits: int = param(3, PAPER, "Lu et al. 2022 public code: minHits (hit streak)")
    track_empty_frames: bool = param(
        True, ASSUMED, "the tracker runs on every frame, so maxAge and the fixed dt count frames "
        "(the public code runs it only on frames with boxes: a track then survives any gap)")
    assoc: str = param(
        "gated", ASSUMED, "'gated': Hungarian on the published cost, a pair kept when inside the "
        "3D gate (a small fast ball's predicted box rarely overlaps its detection); "
        "'published': kept when 1 - cost >= match_threshold")
    kf_p0_v_mps: float = param(
        15.0, ASSUMED, "velocity prior std of a new track (P0 velocity block): a thrown ball "
        "is up to ~15 m/s; 0 = the published P0 (5000 mm^2/s^2, 7 cm/s)")
    kf_p0_a_mps2: float = param(
        20.0, ASSUMED, "acceleration prior std of a new track (~2 g); 0 = the published P0")
    birth_hit: bool = param(
        True, ASSUMED, "the detection that starts a track counts as its first hit, so a "
        "continuously seen ball confirms at its minHits-th frame (published: minHits+1-th)")
    gate_chi2: float = param(
        16.27, ASSUMED, "3D gate: squared Mahalanobis distance, chi^2 with 3 dof at 99.9 %")
    gate_sigma_m: float = param(
        0.05, ASSUMED, "3D gate measurement std at 1 m (box centre, min-depth rule, ball radius)")
    gate_sigma_per_m2: float = param(
        0.01, ASSUMED, "3D gate: plus this x Z^2 (stereo depth error grows with Z^2)")
    depthless_update: bool = param(
        True, ASSUMED, "a box without valid depth (the stereo drops a small fast ball in ~1/3 "
        "of frames) updates a matched track at the track's predicted range; never starts one")
    min_measured: int = param(
        2, ASSUMED, "a track is reported once it also has this many measured 3D points: "
        "bearing-only hits alone leave its range and velocity unknown (1 = the hit streak only)")
    depthless_sigma_m: float = param(
        1.0, ASSUMED, "range std of such a bearing-only update: its range carries no information")
    depthless_birth: bool = param(
        True, ASSUMED, "a box without valid depth may start a bearing-only track (never reported "
        "before its measured points; re-initialised at its first one), so the hit streak counts "
        "from the first frame the ball is seen, not the first with depth")
    size_range_sigma_frac: float = param(
        0.3, ASSUMED, "such a track starts at the range of the ball's apparent size "
        "(fx d / min(w, h)), std this x range: the colour blob is ~6-12 % larger than the "
        "ball and pixelated at 7 px", minimum=0.0)
    prediction: str = param(
        "idealised", ASSUMED, "'idealised' (fixed-g ballistic LSQ, as FAST-Dynamic-Vision) or "
        "'as_coded' (public code: v not updated, a from the filter); ablation30 tuning seed 2: "
        "16/30 vs 6/30 dodges, so the comparison runs the stronger arm")
    predict_steps: int = param(15, PAPER, "Lu et al. 2022 public code: 15 prediction steps")
    predict_dt_s: float = param(0.2, PAPER, "Lu et al. 2022 public code: 0.2 s per step")
    fit_min_points: int = param(
        2, ASSUMED, "idealised fit: 6 unknowns (p0, v0) need >= 2 3D points (g fixed)")
    fit_max_points: int = param(30, ASSUMED, "idealised fit over at most 1 s of track history")
    gravity: float = param(9.81, ASSUMED, "fixed g of the idealised fit (FAST-Dynamic-Vision)")
    clearance_m: float = param(
        0.5, ASSUMED, "the 0.4 m collision distance (paper) plus 0.1 m; FAPP gives no number")
    k_sigma: float = param(
        3.0, ASSUMED, "C = clearance + k sigma (FAPP inflates by the filter uncertainty; 3 sigma)")
    plan_margin_m: float = param(
        0.08, ASSUMED, "the cubic penalty's optimum sits inside its band; plan against C + 8 cm")
    w_c: float = param(
        1e8, ASSUMED, "weight of w max(0, C - d)^3: the optimum then sits ~3 cm inside the "
        "C + 8 cm band (hover test), outside C")
    risk_dt_s: float = param(0.02, ASSUMED, "sampling step of the risk test")
    max_iterations: int = param(
        100, ASSUMED, "L-BFGS cap of one lu2022 solve (memory, delta, past shared with UAD)")
    threat_hold_s: float = param(
        0.5, ASSUMED, "a lost track's last prediction is planned against this long")
    fallback_extra_m: float = param(
        0.15, ASSUMED, "repulsion target: this far beyond C from the closest predicted point")
    horizon_s: float = param(
        3.0, PAPER, "Lu et al. 2022 public code: 15 x 0.2 s prediction horizon")


@dataclass
class Config:
    """The whole configuration; one section per stage."""

    log: LogConfig = field(default_factory=LogConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    threat: ThreatConfig = field(default_factory=ThreatConfig)
    planning: PlanningConfig = field(default_factory=PlanningConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    scoring: ScoringConfig = field(default_factory=ScoringConfig)
    synth: SynthConfig = field(default_factory=SynthConfig)
    baseline: BaselineConfig = field(default_factory=BaselineConfig)

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (JSON/TOML-able)."""
        return dataclasses.asdict(self)

    def hash(self) -> str:
        """sha256 (first 16 hex) of the canonical JSON of every value: the ``config_hash``."""
        blob = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


def _coerce(section: str, name: str, typ: Any, value: Any) -> Any:
    where = f"{section}.{name}"
    if typ in ("float", float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"config {where}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"config {where}: expected a finite number, got {value!r}")
        return float(value)
    if typ in ("int", int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"config {where}: expected an integer, got {value!r}")
        return value
    if typ in ("str", str):
        if not isinstance(value, str):
            raise ConfigError(f"config {where}: expected a string, got {value!r}")
        return value
    if typ in ("bool", bool):
        if not isinstance(value, bool):
            raise ConfigError(f"config {where}: expected true/false, got {value!r}")
        return value
    if typ in ("dict", dict):
        if not isinstance(value, dict):
            raise ConfigError(f"config {where}: expected a table, got {value!r}")
        return dict(value)
    if typ in ("list", list):
        if not isinstance(value, list):
            raise ConfigError(f"config {where}: expected a list, got {value!r}")
        return list(value)
    return value


def apply_overrides(cfg: Config, data: dict[str, Any], source: str = "config") -> Config:
    """Return a copy of ``cfg`` with ``{section: {key: value}}`` applied, validated."""
    cfg = dataclasses.replace(cfg, **{
        f.name: dataclasses.replace(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)})
    sections = {f.name for f in dataclasses.fields(cfg)}
    for sec, values in data.items():
        if sec not in sections:
            raise ConfigError(
                f"{source}: unknown section [{sec}]; known: {', '.join(sorted(sections))}")
        if not isinstance(values, dict):
            raise ConfigError(f"{source}: [{sec}] must be a table of key = value")
        obj = getattr(cfg, sec)
        hints = typing.get_type_hints(type(obj))
        fields = {f.name: f for f in dataclasses.fields(obj)}
        for key, value in values.items():
            if key not in fields:
                raise ConfigError(
                    f"{source}: unknown key {sec}.{key}; known: {', '.join(sorted(fields))}")
            v = _coerce(sec, key, hints[key], value)
            lo = fields[key].metadata.get("minimum")
            if lo is not None and (v < lo or (lo == 0 and isinstance(v, float) and v <= 0)):
                bound = "> 0" if lo == 0 and isinstance(v, float) else f">= {lo}"
                raise ConfigError(f"{source}: {sec}.{key} = {value!r} must be {bound}")
            setattr(obj, key, v)
    return cfg


def parse_assignment(text: str) -> tuple[str, str, Any]:
    """Parse ``section.key=value`` (value as TOML) into ``(section, key, value)``."""
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise ConfigError(f"--set {text!r}: expected SECTION.KEY=VALUE, e.g. threat.alpha=0.5")
    lhs, rhs = text.split("=", 1)
    sec, key = lhs.strip().split(".", 1)
    try:
        value = tomllib.loads(f"v = {rhs.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = rhs.strip()
    return sec, key, value


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """Parse a TOML file, or raise one clear :class:`ConfigError` naming ``what`` it is."""
    if not path.is_file():
        raise ConfigError(f"{what} {path} not found; pass an existing TOML file")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{what} {path} is not valid TOML: {exc}") from None


def load_config(path: str | Path | None = None, sets: list[str] | None = None,
                mount: str | None = None) -> Config:
    """Load defaults, then a TOML file (if given), then ``SECTION.KEY=VALUE`` overrides,
    then ``mount`` (the ``--mount`` text, :func:`mount_from_text`)."""
    cfg = Config()
    if path is not None:
        p = Path(path)
        cfg = apply_overrides(cfg, read_toml(p, "config file"), source=str(p))
    for s in sets or []:
        sec, key, value = parse_assignment(s)
        cfg = apply_overrides(cfg, {sec: {key: value}}, source="--set")
    cfg.log.camera_mount = check_mount(cfg.log.camera_mount, "log.camera_mount")
    if mount is not None:
        cfg.log.camera_mount = mount_from_text(mount)
    check_values(cfg)
    if cfg.perception.gravity != cfg.threat.gravity:
        raise ConfigError(f"perception.gravity ({cfg.perception.gravity}) and threat.gravity "
                          f"({cfg.threat.gravity}) must agree: set both")
    return cfg


#: the default mount rotation: a forward-looking camera's ROS optical frame (z forward,
#: x right, y down) in a body frame with x forward and z up (REP 103), as [x, y, z, w]
FORWARD_OPTICAL_Q = [0.5, -0.5, 0.5, -0.5]


# -- what a config may set: checked by load_config after every override, before work ----
# A parameter whose default is > 0 may not be set negative (a sign slip); the tables
# below add what must be > 0, the fractions and the upper bounds beyond which a value
# is a typo or a unit mistake (ms vs s, mm vs m), and the string parameters' choices.
_STRICTLY_POSITIVE = (
    "log.pair_tolerance_ms", "log.pose_max_gap_ms", "log.camera_max_gap_ms", "sim.uav_lag_s",
    "sim.sim_dt_s", "sim.uav_v_max", "sim.uav_a_max", "synth.camera_rate_hz", "synth.mocap_rate_hz",
    "synth.width", "synth.height", "synth.fx", "synth.fy", "synth.depth_max_m",
    "perception.gravity", "threat.gravity", "baseline.gravity", "planning.horizon_s",
    "planning.v_max", "planning.a_max", "planning.pieces", "planning.samples_per_piece",
    "perception.depth_max_m", "perception.prediction_horizon_s", "threat.risk_check_dt_s",
    "scoring.collision_distance_m", "baseline.kf_dt_s", "baseline.predict_dt_s",
    "baseline.risk_dt_s", "baseline.det_input_size", "baseline.ball_diameter_m")
_FRACTIONS = (
    "perception.keypoint_min_score", "perception.det_score_thr", "perception.det_nms_iou",
    "perception.track_iou_min", "perception.person_dedup_iou",
    "perception.depth_min_valid_fraction", "synth.mocap_dropout", "synth.keypoint_miss_rate",
    "synth.keypoint_swap_rate", "baseline.min_fill", "baseline.colour_min_score",
    "baseline.det_conf", "baseline.det_nms_iou", "baseline.depth_box_fraction",
    "baseline.w_iou", "baseline.w_hist", "baseline.match_threshold")
_MAXIMA: dict[str, float] = {
    "synth.mocap_rate_hz": 2000.0, "synth.camera_rate_hz": 1000.0, "synth.width": 8192,
    "synth.height": 8192, "synth.fx": 1e5, "synth.fy": 1e5, "synth.depth_max_m": 100.0,
    "synth.jpeg_quality": 100, "synth.png_level": 9, "synth.keypoint_latency_ms": 10_000.0,
    "perception.depth_window_px": 101, "perception.depth_max_m": 100.0,
    "perception.spline_window_n": 1000, "perception.prediction_horizon_s": 60.0,
    "perception.gravity": 100.0, "threat.gravity": 100.0, "baseline.gravity": 100.0,
    "sim.uav_lag_s": 10.0, "sim.sim_dt_s": 1.0, "sim.uav_v_max": 100.0,
    "sim.uav_a_max": 1000.0, "planning.horizon_s": 60.0, "planning.pieces": 100,
    "planning.samples_per_piece": 1000, "planning.lbfgs_max_iterations": 100_000,
    "log.tf_static_wait_ms": 600_000.0, "log.pose_max_gap_ms": 600_000.0,
    "log.pair_tolerance_ms": 10_000.0, "log.keypoint_tolerance_ms": 10_000.0,
    "log.camera_max_gap_ms": 600_000.0,
    "log.mocap_offset_ms": 3_600_000.0, "baseline.det_input_size": 8192,
}
_CHOICES: dict[str, tuple[str, ...]] = {
    "sim.latency": ("model", "measured"), "synth.png_deflate": ("isal", "zlib"),
    "baseline.prediction": ("as_coded", "idealised"), "log.mocap_up_axis": ("z", "y"),
}


def check_values(cfg: Config) -> None:
    """Raise :class:`ConfigError` (one line) for a value no rig or run can have."""
    for sec in dataclasses.fields(cfg):
        obj, default = getattr(cfg, sec.name), getattr(Config(), sec.name)
        for f in dataclasses.fields(obj):
            name, v, d = f"{sec.name}.{f.name}", getattr(obj, f.name), getattr(default, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                if name in _CHOICES and v not in _CHOICES[name]:
                    raise ConfigError(f"config {name} = {v!r}; use one of "
                                      f"{', '.join(_CHOICES[name])}")
                continue
            if not math.isfinite(v):
                raise ConfigError(f"config {name} = {v!r}: expected a finite number")
            if name in _STRICTLY_POSITIVE and v <= 0:
                raise ConfigError(f"config {name} = {v!r} must be > 0")
            if isinstance(d, (int, float)) and not isinstance(d, bool) and d > 0 and v < 0:
                raise ConfigError(f"config {name} = {v!r} must not be negative")
            if name in _FRACTIONS and not 0 <= v <= 1:
                raise ConfigError(f"config {name} = {v!r} must be a fraction in [0, 1]")
            if name in _MAXIMA and abs(v) > _MAXIMA[name]:
                raise ConfigError(f"config {name} = {v!r} is beyond {_MAXIMA[name]:g}: a typo "
                                  "or a unit mistake?")


def check_trial_id(trial_id: Any, where: str) -> str:
    """A trial id names a file and a folder directly under ``--out``: a non-empty name
    without path separators or control characters, not ``.``/``..``, not starting with
    ``-`` and at most 200 characters (so outputs never land outside ``--out``)."""
    if (not isinstance(trial_id, str) or trial_id in ("", ".", "..")
            or trial_id.startswith("-") or len(trial_id) > 200
            or any(c in trial_id for c in "/\\") or not trial_id.isprintable()):
        raise ConfigError(f"{where}: trial_id {trial_id!r} is not a plain file name (no path "
                          "separators, not '.' or '..'); outputs must stay inside --out")
    return trial_id


def _finite_list(value: Any, n: int, where: str) -> list[float]:
    if (not isinstance(value, (list, tuple)) or len(value) != n
            or any(isinstance(v, bool) or not isinstance(v, (int, float))
                   or not math.isfinite(v) for v in value)):
        raise ConfigError(f"{where}: expected {n} finite numbers, got {value!r}")
    return [float(v) for v in value]


def check_mount(mount: dict[str, Any], where: str) -> dict[str, Any]:
    """Validate a camera mount table (``{}`` = none): ``parent``/``child`` frame names
    (``child`` "" = camera_info's frame), ``translation`` [x, y, z] in metres and
    ``quaternion`` [x, y, z, w] (unit within 1 %, normalised; default
    :data:`FORWARD_OPTICAL_Q`). Raises ConfigError."""
    if not mount:
        return {}
    if not isinstance(mount, dict):
        raise ConfigError(f"{where}: expected a table, got {mount!r}")
    known = {"parent", "child", "translation", "quaternion"}
    extra = sorted(set(mount) - known)
    if extra:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(extra)}; known: "
                          f"{', '.join(sorted(known))}")
    if "translation" not in mount:
        raise ConfigError(f"{where}: 'translation' (metres, [x, y, z]) is required")
    out = {"parent": mount.get("parent", "uav"), "child": mount.get("child", "")}
    for k in ("parent", "child"):
        if not isinstance(out[k], str):
            raise ConfigError(f"{where}.{k}: expected a frame name, got {out[k]!r}")
    if not out["parent"]:
        raise ConfigError(f"{where}.parent: the mocap body's frame name is empty")
    out["translation"] = _finite_list(mount["translation"], 3, f"{where}.translation")
    if max(abs(v) for v in out["translation"]) > 10.0:
        raise ConfigError(f"{where}.translation = {out['translation']}: a camera more than "
                          "10 m from the body's origin is not a mount (metres, not mm?)")
    q = _finite_list(mount.get("quaternion", FORWARD_OPTICAL_Q), 4, f"{where}.quaternion")
    norm = math.sqrt(sum(v * v for v in q))
    if abs(norm - 1.0) > 0.01:
        raise ConfigError(f"{where}.quaternion = {q} is not a unit quaternion [x, y, z, w] "
                          f"(norm {norm:.4g})")
    out["quaternion"] = [v / norm for v in q]
    return out


def mount_from_text(text: str) -> dict[str, Any]:
    """``--mount X,Y,Z[,QX,QY,QZ,QW]`` (metres; camera frame in the mocap body's frame)
    as a ``log.camera_mount`` table. Raises ConfigError on anything else."""
    try:
        vals = [float(v) for v in text.replace(" ", "").split(",") if v != ""]
    except ValueError:
        vals = []
    if len(vals) not in (3, 7):
        raise ConfigError(f"--mount {text!r}: expected X,Y,Z or X,Y,Z,QX,QY,QZ,QW (metres, "
                          "quaternion x,y,z,w of the camera frame in the mocap body's frame)")
    mount: dict[str, Any] = {"translation": vals[:3]}
    if len(vals) == 7:
        mount["quaternion"] = vals[3:]
    return check_mount(mount, "--mount")


def describe(cfg: Config | None = None) -> list[dict[str, Any]]:
    """Every parameter as ``{name, value, provenance, why}`` rows."""
    cfg = cfg or Config()
    rows = []
    for sec in dataclasses.fields(cfg):
        obj = getattr(cfg, sec.name)
        for f in dataclasses.fields(obj):
            rows.append({
                "name": f"{sec.name}.{f.name}",
                "value": getattr(obj, f.name),
                "provenance": f.metadata.get("provenance", "?"),
                "why": f.metadata.get("why", ""),
            })
    return rows
