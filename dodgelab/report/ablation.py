"""``dodgelab report ablation``: results -> tables, grids, figures, Markdown/HTML/CSV/Parquet.

Results in, documents out: :func:`build_report` takes a list of result dicts
(``result.json`` / sweep lines) and writes ``report.md``, ``report.html``
(self-contained), ``figures/*.png``, ``trials.csv``, ``trials.parquet`` and
``summary.csv``. Same results -> byte-identical tables, CSV and figures. It reads no
recording and runs no replay: the only other input is the ``trace.npz`` of a run folder
(the top-down paths figure). Replaying what is missing first is
:func:`dodgelab.runner.run_ablation`.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import platform
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from dodgelab.errors import ConfigError, DodgelabError, InputNotFoundError, UsageError
from dodgelab.fileio import atomic_write
from dodgelab.report import figures as F  # noqa: N812
from dodgelab.report import tables as T  # noqa: N812
from dodgelab.report.html import (
    Block,
    Code,
    FigureBlock,
    Heading,
    LinkRow,
    LinksBlock,
    Para,
    TableBlock,
    render_html,
    render_markdown,
)

# ---------------------------------------------------------------------------------------
# loading results
# ---------------------------------------------------------------------------------------

def read_jsonl(path: Path) -> list[dict[str, Any]]:
    """Every complete line of a results JSONL (a torn last line is ignored, not repaired)."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text ({exc})") from None
    lines = text.split("\n")
    torn = lines.pop()  # '' if the file ends with a newline
    out = []
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{path}:{i}: not a JSON result line ({exc.msg})") from None
    if torn.strip():
        with contextlib.suppress(json.JSONDecodeError):  # an interrupted writer's last line
            out.append(json.loads(torn))
    return out


def load_results(paths: Sequence[Path]) -> tuple[list[dict[str, Any]], dict[tuple[str, str], Path]]:
    """Results from ``results.jsonl`` files, ``result.json`` files or folders of them.

    Returns the results (in file order) and the run folders found for them:
    ``{(arm label, trial): folder with trace.npz}`` (``replay`` batch layout:
    ``DIR/results.jsonl`` next to ``DIR/<trial>/``).
    """
    results: list[dict[str, Any]] = []
    runs: dict[tuple[str, str], Path] = {}
    for p in paths:
        p = Path(p)
        if not p.exists():
            raise InputNotFoundError(f"{p}: no such results file or folder")
        if p.is_dir():
            files = [p / "results.jsonl"] if (p / "results.jsonl").is_file() else \
                sorted(p.rglob("result.json"))
            if not files:
                raise InputNotFoundError(f"{p}: no results.jsonl or result.json inside")
        else:
            files = [p]
        for f in files:
            if f.suffix == ".jsonl":
                got = read_jsonl(f)
            else:
                try:
                    data = json.loads(f.read_text(encoding="utf-8"))
                except (json.JSONDecodeError, UnicodeDecodeError) as exc:
                    raise ConfigError(f"{f}: not valid JSON ({exc})") from None
                got = data if isinstance(data, list) else [data]
            for r in got:
                if not isinstance(r, dict) or "trial" not in r or "planner" not in r:
                    raise ConfigError(f"{f}: not a dodgelab result (needs 'trial' and "
                                      "'planner')")
                results.append(r)
                run = f.parent / str(r["trial"]) if f.suffix == ".jsonl" else f.parent
                if (run / "trace.npz").is_file() and _same_run(run / "result.json", r):
                    runs.setdefault((T.arm_of(r).label, str(r["trial"])), run)
    return results, runs


def _same_run(path: Path, r: dict[str, Any]) -> bool:
    try:
        other = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return False
    return all(other.get(k) == r.get(k) for k in ("trial", "planner", "config_hash")) \
        and T.system_of(other) == T.system_of(r)


# ---------------------------------------------------------------------------------------
# build_report: pure from results
# ---------------------------------------------------------------------------------------

def _versions() -> dict[str, str]:
    def ver(name: str) -> str:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return "?"

    return {"dodgelab": ver("dodgelab"), "python": platform.python_version(),
            "numpy": np.__version__, "pandas": ver("pandas"), "matplotlib": ver("matplotlib")}


def select_results(results: Sequence[dict[str, Any]], planners: Sequence[str],
                   systems: Sequence[str] | None) -> tuple[list[dict[str, Any]], int, int]:
    """Keep the requested planners/systems, one result per (trial, arm): the first seen.

    Returns ``(kept, dropped as not requested, dropped as duplicates)``.
    """
    kept, seen = [], set()
    skipped = dup = 0
    for r in results:
        arm = T.arm_of(r)
        if systems and arm.system not in systems:
            skipped += 1
            continue
        if planners and arm.system == T.DEFAULT_SYSTEM and arm.planner not in planners:
            skipped += 1
            continue
        key = (str(r.get("trial")), arm)
        if key in seen:
            dup += 1
            continue
        seen.add(key)
        kept.append(r)
    return kept, skipped, dup


def _frame(rows: list[dict[str, Any]]) -> Any:
    """``trials`` DataFrame: stable column order; 0/1 columns as nullable Int64."""
    import pandas as pd

    df = pd.DataFrame(rows, columns=T.column_order(rows))
    for c in ("success", "scored"):
        if c in df:
            df[c] = df[c].astype("Int64")
    for c in df.columns:
        if df[c].dtype == object:
            kinds = {type(v) for v in df[c] if v is not None and not
                     (isinstance(v, float) and math.isnan(v))}
            if len(kinds) > 1:  # a mixed column (Parquet needs one type): as text
                df[c] = [None if v is None else str(v) for v in df[c]]
    return df


def build_report(results: list[dict[str, Any]], out_dir: Path, command: str,
                 planners: list[str], systems: list[str] | None = None, *,
                 runs: dict[tuple[str, str], Path] | None = None,
                 title: str | None = None) -> Path:
    """Write the full report for ``results`` into ``out_dir``; returns ``report.md``.

    ``planners`` orders (and filters) the default system's planners; ``systems`` filters
    and orders systems (None: every system present). ``runs`` maps ``(arm label, trial)`` to
    a run folder with ``trace.npz`` (optional, used only for the top-down paths figure).
    """
    out_dir = Path(out_dir)
    kept, skipped, dup = select_results(results, planners, systems)
    if not kept:
        raise UsageError("no results to report for the planners/systems asked for "
                         f"(planners {','.join(planners) or '-'}, systems "
                         f"{','.join(systems or []) or 'any'})")
    rows = [T.flatten_result(r) for r in kept]
    arms = T.arm_order((T.arm_of(r) for r in kept), planners, systems)
    rank = {a.label: i for i, a in enumerate(arms)}
    rows.sort(key=lambda r: (rank[r["arm"]], r["trial"]))
    summary = T.summarize(rows, arms)
    collision = _collision(kept)

    out_dir.mkdir(parents=True, exist_ok=True)
    fig_dir = out_dir / "figures"
    fig_dir.mkdir(exist_ok=True)
    df = _frame(rows)
    atomic_write(out_dir / "trials.csv", df.to_csv(index=False, lineterminator="\n"))
    import io

    buf = io.BytesIO()
    df.to_parquet(buf, index=False)
    atomic_write(out_dir / "trials.parquet", buf.getvalue())
    import pandas as pd

    atomic_write(out_dir / "summary.csv",
                 pd.DataFrame(summary).to_csv(index=False, lineterminator="\n"))

    blocks = _document(kept, rows, arms, summary, command, collision, skipped, dup,
                       runs or {}, title, out_dir)
    for b in blocks:
        if isinstance(b, FigureBlock):
            atomic_write(fig_dir / b.name, b.png)
    atomic_write(out_dir / "report.md", render_markdown(blocks))
    atomic_write(out_dir / "report.html",
                 render_html(blocks, title or "dodgelab ablation report"))
    return out_dir / "report.md"


def _collision(results: Sequence[dict[str, Any]]) -> float:
    for r in results:
        c = (r.get("scoring") or {}).get("collision_distance_m")
        if c is not None:
            return float(c)
    return 0.4


def _document(results: list[dict[str, Any]], rows: list[dict[str, Any]], arms: list[T.Arm],
              summary: list[dict[str, Any]], command: str, collision: float, skipped: int,
              dup: int, runs: dict[tuple[str, str], Path],
              title: str | None, out_dir: Path | None = None) -> list[Block]:
    v = _versions()
    b: list[Block] = [Heading(title or "dodgelab ablation report", 1),
                      Para("Command:"), Code(command or "(not recorded)"),
                      Para("Versions: " + ", ".join(f"{k} {x}" for k, x in v.items()) + ".")]
    hashes: dict[str, list[str]] = {}
    for s in summary:
        for h in s["config_hashes"].split():
            hashes.setdefault(h, []).append(s["arm"])
    b.append(Para("Config hash(es): " + "; ".join(f"`{h}` ({', '.join(a)})"
                                                   for h, a in sorted(hashes.items())) + "."))
    n_uns = sum(s["unscored"] for s in summary)
    n_err = sum(s["errors"] for s in summary)
    status: dict[str, int] = {}
    for r in rows:
        if not r["scored"] and not r["errored"]:
            k = str(r.get("scoring.status") or "unavailable")
            status[k] = status.get(k, 0) + 1
    why = ", ".join(f"{n} {k}" for k, n in sorted(status.items()))
    counts = (f"{len(results)} result(s): {len(rows) - n_uns - n_err} scored, {n_uns} "
              f"unscored{f' ({why})' if why else ''} and {n_err} with a replay error "
              "(errors): unscored trials and errors are counted separately and excluded "
              "from every rate and mean.")
    gaps = [r for r in rows if r.get("scored") and r.get("scoring.gap_flagged")]
    if gaps:
        counts += (f" {len(gaps)} scored result(s) bridge a track gap at the closest approach "
                   "longer than scoring.max_track_gap_s (a mocap dropout: `scoring.gap_flagged`"
                   " and `scoring.track_gap_s` in trials.csv); they count as scored.")
    if skipped:
        counts += f" {skipped} result(s) of other planners/systems were left out."
    if dup:
        counts += f" {dup} duplicate result(s) (same trial and arm) were ignored."
    b.append(Para(counts))
    errs = [r for r in rows if r.get("error")]
    if errs:
        b.append(TableBlock(T.Table(
            "Replay errors" + (f" (first 10 of {len(errs)})" if len(errs) > 10 else ""),
            ["trial", "arm", "error"], [[r["trial"], r["arm"], str(r["error"])[:160]]
                                       for r in errs[:10]])))
    if any(a.system == T.BASELINE_SYSTEM for a in arms):
        b.append(Para(f"Lu et al. 2022 (`{T.BASELINE_SYSTEM}`): {T.LU2022_NOTE}."))

    b += [Heading("Dodging strategies"), TableBlock(T.table_iii(summary)),
          TableBlock(T.triggers_table(summary)), TableBlock(T.failure_table(summary))]
    pairs = T.paired_comparisons(rows, arms)
    if pairs:
        b.append(TableBlock(T.paired_stats_table(pairs)))
    b += [
          FigureBlock("success_rate.png", "Success rate per arm with Wilson 95 % intervals.",
                      F.success_rate_figure(summary)),
          FigureBlock("d_min.png", f"d_min per trial and arm; dashed: collision distance "
                                   f"{collision:g} m.",
                      F.d_min_figure([(a.label, [r["d_min_m"] for r in rows
                                                 if r["arm"] == a.label and r["scored"]])
                                      for a in arms], collision))]

    b.append(Heading("System comparison"))
    sys_arms = T.system_arms(arms, next((a.planner for a in arms
                                         if a.system == T.DEFAULT_SYSTEM), None))
    if len(sys_arms) >= 2:
        b += [TableBlock(T.system_table(T.system_comparison(rows, sys_arms))),
              TableBlock(T.paired_table(rows, sys_arms))]
        lane_arms = sys_arms[:2]
        b.append(Para(f"Timeline: `{lane_arms[0].label}` against `{lane_arms[1].label}`."))
    else:
        b.append(Para("Only one system in these results, so no system comparison; run with "
                      "`--systems papt-uad,lu2022` for PAPT + UAD against Lu et al. 2022. "
                      + ("The timeline below compares two arms instead."
                         if len(arms) >= 2 else "")))
        b.append(TableBlock(T.system_table(T.system_comparison(rows, sys_arms))))
        lane_arms = arms[:2]
    b += _timeline_and_paths(rows, lane_arms, runs)

    gg = T.grid_groups(rows)
    grids = [g for a in arms if (g := T.success_grid(rows, a, gg)) is not None]
    b.append(Heading("Success rate by distance, speed band and angle"))
    if grids:
        b += [TableBlock(T.grid_table(g)) for g in grids]
    else:
        b.append(Para("No experiment group has distance, speed band and angle as grid "
                      "factors (a full factorial of their levels; run a suite such as `grid` "
                      "to get this table)."))
    bds = T.breakdowns(rows, arms)
    b.append(Heading("Robustness"))
    if bds:
        b += [TableBlock(T.breakdown_table(x, arms)) for x in bds]
    else:
        b.append(Para("No factor with two or more levels (hand / wind-up, motion, thrower, "
                      "projectile, occlusion, lighting) within one experiment group of these "
                      "trials (levels are never pooled across groups)."))
    b += _view_commands(runs, arms, out_dir)
    b.append(Heading("Files"))
    b.append(Para("`trials.csv` / `trials.parquet`: one row per trial and arm, every factor "
                  "and metric flattened (`success` 0/1, empty when unscored; "
                  "`scoring.status`, `scoring.failure`, `triggers`). `summary.csv`: one row "
                  "per arm (success_rate as a fraction, Wilson and bootstrap intervals, "
                  "errors, false alarms per minute, pre-emptive successes, failure classes). "
                  "`figures/`: the PNG figures."))
    return b


def view_command(folders: Sequence[Path], trial: str) -> str:
    """The ``dodgelab view`` command that opens ``folders`` (one per arm) side by side."""
    import shlex

    return " ".join(["dodgelab view", *(shlex.quote(str(f)) for f in folders), "--out",
                     shlex.quote(f"{trial}-side-by-side.rrd"), "--spawn"])


def _view_commands(runs: dict[tuple[str, str], Path], arms: list[T.Arm],
                   out_dir: Path | None = None) -> list[Block]:
    """Per trial, each arm's ``result.json`` and ``replay.rrd`` (links relative to
    ``out_dir``) and the command that opens its arms side by side in Rerun (every arm's
    replay folder with a ``trace.npz``)."""
    rows = []
    for trial in sorted({t for _, t in runs}):
        have = [(a.label, runs[(a.label, trial)]) for a in dict.fromkeys(arms)
                if (a.label, trial) in runs]
        links = [(f"{label} {f}", Path(os.path.relpath(d / f, out_dir)).as_posix()
                  if out_dir is not None else (d / f).as_posix())
                 for label, d in have for f in ("result.json", "replay.rrd")
                 if (d / f).is_file()]
        folders = [d for _, d in have if (d / "trace.npz").is_file()]
        cmd = view_command(folders, trial) if len(folders) >= 2 else None
        if links or cmd:
            rows.append(LinkRow(trial, links, cmd))
    if not rows:
        return []
    return [Heading("Per trial: files and arms side by side in Rerun"),
            Para("Each arm's result and recording, and the command that writes one Rerun "
                 "recording with every arm under its own entity root on one time axis (one "
                 "3D view with every flown path) and opens it:"),
            LinksBlock(rows)]


def _timeline_and_paths(rows: list[dict[str, Any]], lane_arms: list[T.Arm],
                        runs: dict[tuple[str, str], Path]) -> list[Block]:
    if not lane_arms:
        return []
    a = lane_arms[0]
    bb = lane_arms[1] if len(lane_arms) > 1 else a
    trial = T.pick_timeline_trial(rows, a, bb)
    if trial is None:
        return [Para("No trial common to the compared arms: no timeline.")]
    lanes = []
    for arm in dict.fromkeys(lane_arms):
        r = next(x for x in rows if x["arm"] == arm.label and x["trial"] == trial)
        ev = {k: r.get(f"events.{k}") for k in T.EVENT_KEYS}
        ok = None if r["success"] is None else bool(r["success"])
        lanes.append(F.Lane(arm.label, ev, ok, r.get("d_min_m")))
    out: list[Block] = [FigureBlock(
        "timeline.png", f"Timeline of trial {trial}: events of each system on one time axis "
                        "(dashed: the true release).", F.timeline_figure(trial, lanes))]
    sets, proj, recd = [], None, None
    for arm in dict.fromkeys(lane_arms):
        run = runs.get((arm.label, trial))
        got = read_run_paths(run / "trace.npz", arm.label) if run is not None else None
        if got is not None:
            sets.append(got[0])
            if proj is None and got[1] is not None:
                proj, recd = got[1], got[2]
    if not sets:
        out.append(Para(f"Top-down paths of trial {trial}: skipped — no `trace.npz` for "
                        "it (reports built from results alone, or from sweep results, have "
                        "no trajectories)."))
        return out
    if proj is not None:
        for s in sets:
            s.closest_xy = _closest(s, proj)
    out.append(FigureBlock("paths.png", f"Top-down paths of trial {trial}: recorded and "
                                        "flown UAV paths, accepted plans, the real "
                                        "projectile; X marks the closest approach.",
                           F.paths_figure(trial, sets,
                                          None if proj is None else proj[1][:, :2],
                                          recd)))
    if proj is None:
        out.append(Para("(The run has no projectile track, so the projectile is not "
                        "drawn.)"))
    return out


@dataclass
class _Flown(F.PathSet):
    t_s: np.ndarray | None = None
    p3: np.ndarray | None = None


def read_run_paths(path: Path, label: str
                   ) -> tuple[F.PathSet, tuple[np.ndarray, np.ndarray] | None,
                              np.ndarray | None] | None:
    """From a run's ``trace.npz``: the flown path and accepted plans, the real projectile
    ``(t_s, p)`` (None without one) and the recorded UAV x–y; None if unreadable."""
    from dodgelab.export.view import read_trace_npz

    if not path.is_file():
        return None
    try:
        tr = read_trace_npz(path)
    except DodgelabError:
        return None
    p3 = np.asarray(tr.sim_p, float).reshape(-1, 3)
    plans = [np.asarray(pl.positions, float).reshape(-1, 3)[:, :2]
             for pl in tr.plans if pl.accepted]
    flown = _Flown(label, p3[:, :2], plans, None, np.asarray(tr.sim_t, float), p3)
    proj = None
    if len(tr.projectile_t) >= 2:
        proj = (np.asarray(tr.projectile_t, float), np.asarray(tr.projectile_p, float))
    return flown, proj, np.asarray(tr.recorded_p, float).reshape(-1, 3)[:, :2]


def _closest(s: F.PathSet, proj: tuple[np.ndarray, np.ndarray]) -> np.ndarray | None:
    if not isinstance(s, _Flown) or s.t_s is None or len(s.t_s) < 2 or len(proj[0]) < 2:
        return None
    pt, pp = proj
    lo, hi = max(s.t_s[0], pt[0]), min(s.t_s[-1], pt[-1])
    keep = (pt >= lo) & (pt <= hi)
    if not keep.any():
        return None
    tq = pt[keep]
    u = np.stack([np.interp(tq, s.t_s, s.p3[:, k]) for k in range(3)], axis=1)
    i = int(np.argmin(np.linalg.norm(u - pp[keep], axis=1)))
    return u[i, :2]
