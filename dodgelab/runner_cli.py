"""Typer commands ``dodgelab report ablation`` and ``dodgelab sweep`` (thin: parse, call
:mod:`dodgelab.runner`).

Wire them into the main app with :func:`register` (or by hand, see its docstring).
"""


import shlex
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated

import typer

from dodgelab.errors import UsageError

REPORT_ABLATION_EPILOG = ("Example: dodgelab report ablation sample_logs/smoke --planners "
                          "uad,uad-notemporal,uad-nospatial,hover --out reports/smoke")
REPORT_EPILOG = ("Example: dodgelab report ablation sample_logs/smoke --planners uad,hover "
                 "--out out/report-smoke")
SWEEP_EPILOG = ("Example: dodgelab sweep sample_logs/smoke --param uad.alpha=0.5,1,2 "
                "--planners uad --out out/sweep-alpha --jobs 2\n\n"
                "On Dask (needs the dask extra: pip install 'dodgelab[dask]'): dodgelab sweep "
                "sample_logs/smoke --param uad.alpha=0.5,1,2 --planners uad --out "
                "out/sweep-alpha --executor dask --jobs 2")


def _command() -> str:
    """The command line as typed (``dodgelab`` + the arguments), shell-quoted."""
    return shlex.join(["dodgelab", *sys.argv[1:]])


def _split_list(text: str | None, what: str) -> list[str]:
    items = [s.strip() for s in (text or "").split(",") if s.strip()]
    if text is not None and not items:
        raise UsageError(f"{what}: give a comma-separated list, e.g. uad,uad-notemporal")
    if len(set(items)) != len(items):
        raise UsageError(f"{what}: a name is repeated in {text!r}")
    return items


def _load_config(config: Path | None, sets: list[str] | None):
    from dodgelab.config import load_config
    from dodgelab.sweep import resolve_sets

    return load_config(config, resolve_sets(sets))


def _progress_bar(description: str) -> tuple[object, Callable[[int, int], None]]:
    """The CLI's progress (a bar on a terminal, plain lines otherwise) and its updater."""
    from dodgelab.cli import Progress

    prog = Progress(description)

    def update(done: int, total: int) -> None:
        if done:  # a line per finished trial, not one for the start
            prog.update(done, total)

    return prog, update


InputsArg = Annotated[list[Path] | None, typer.Argument(
    help="Recordings (.mcap, rosbag2 folders, .bag), folders of them, or suite.json files. "
         "May be omitted with --from-results.", show_default=False)]
ConfigOpt = Annotated[Path | None, typer.Option(
    "--config", help="TOML config file (see `dodgelab config`).", show_default=False)]
SetOpt = Annotated[list[str] | None, typer.Option(
    "--set", help="Override one parameter, SECTION.KEY=VALUE (repeatable; uad.KEY is an alias "
                  "of threat.KEY / planning.KEY).", show_default=False)]


def report_ablation(
    inputs: InputsArg = None,
    planners: Annotated[str, typer.Option(
        "--planners", help="Comma-separated planners of PAPT + UAD to compare (uad, "
                           "uad-notemporal, uad-nospatial, hover, or module:Class).")
    ] = "uad,uad-notemporal,uad-nospatial",
    systems: Annotated[str | None, typer.Option(
        "--systems", help="Comma-separated systems: papt-uad (the planners above) and/or "
                          "lu2022 (the baseline: reimplemented from the published "
                          "description; detector replaced by a colour-and-shape detector). "
                          "Default: papt-uad, or every system in --from-results.",
        show_default=False)] = None,
    out_dir: Annotated[Path, typer.Option(
        "--out", help="Report folder: report.md, report.html, trials.csv/.parquet, "
                      "summary.csv, figures/, and runs/PLANNER/TRIAL/ for new replays.")
    ] = Path("reports/ablation"),
    from_results: Annotated[list[Path] | None, typer.Option(
        "--from-results", help="Existing results: a results.jsonl (from `replay` or "
                               "`sweep`), a result.json, or a folder of them (repeatable). "
                               "Only what they lack is replayed.", show_default=False)] = None,
    jobs: Annotated[int, typer.Option(
        "--jobs", help="Trials replayed in parallel (processes).", min=1)] = 1,
    config: ConfigOpt = None,
    sets: SetOpt = None,
) -> None:
    """Replay the trials with each planner/system (reusing results that exist) and write the
    ablation report: Table III layout, system comparison, success-rate grid, robustness
    breakdowns, figures, Markdown + self-contained HTML, trials.csv/.parquet, summary.csv.
    """
    from dodgelab.runner import run_ablation, tune_malloc

    tune_malloc()  # this process replays too (and its forked workers inherit it)
    pl = _split_list(planners, "--planners")
    sy = _split_list(systems, "--systems") if systems is not None else None
    if not inputs and not from_results:
        raise UsageError("give INPUT recordings/folders/suite.json, or --from-results FILE")
    cfg = _load_config(config, sets)
    if inputs:  # replays may be needed: fail now, before any output, on a bad name
        from dodgelab.systems import check_planner

        for system in sy or ["papt-uad"]:
            check_planner(None, system, cfg)
        if sy is None or "papt-uad" in sy:
            for p in pl:
                check_planner(p, "papt-uad", cfg)
        from dodgelab.cli import note_kernel_compiles

        note_kernel_compiles()  # a cold kernel cache: one line before the first compile
    prog, update = _progress_bar("replay")
    with prog:  # type: ignore[attr-defined]
        path = run_ablation(list(inputs or []), pl, sy, out_dir,
                            from_results=list(from_results or []), jobs=jobs, config=cfg,
                            command=_command(), progress=update,
                            pause=prog.paused)  # type: ignore[attr-defined]
    from dodgelab.cli import out

    out.print(f"wrote {path} (+ report.html, summary.csv, trials.csv, trials.parquet, "
              f"figures/) in {out_dir}")
    import csv

    with open(Path(out_dir) / "summary.csv", encoding="utf-8", newline="") as fh:
        n_err = sum(int(float(row.get("errors") or 0)) for row in csv.DictReader(fh))
    if n_err:
        from dodgelab.errors import TrialsFailedError

        raise TrialsFailedError(f"{n_err} replay(s) raised; they are in the report's 'errors' "
                                "column and the 'Replay errors' table, excluded from every "
                                "rate")


def sweep(
    inputs: Annotated[list[Path], typer.Argument(
        help="Recordings (.mcap, rosbag2 folders, .bag), folders of them, or suite.json "
             "files. With Dask the workers read them from the same paths.")],
    param: Annotated[list[str] | None, typer.Option(
        "--param", help="A parameter and its values, SECTION.KEY=V1,V2,... (repeatable; the "
                        "sweep is the cross product). uad.KEY is an alias of threat.KEY or "
                        "planning.KEY, e.g. uad.alpha=0.5,1,2.", show_default=False)] = None,
    planners: Annotated[str, typer.Option(
        "--planners", help="Comma-separated planners, each run at every grid point.")
    ] = "uad",
    out_dir: Annotated[Path, typer.Option(
        "--out", help="Sweep folder: results.jsonl (streamed, resumable) and sweep.json.")
    ] = Path("out/sweep"),
    executor: Annotated[str, typer.Option(
        "--executor", help="local (process pool on this machine) or dask (distributed).")
    ] = "local",
    scheduler: Annotated[str | None, typer.Option(
        "--scheduler", help="Dask scheduler address, tcp://HOST:PORT (with --executor dask); "
                            "without it a LocalCluster of --jobs workers is started.",
        show_default=False)] = None,
    jobs: Annotated[int, typer.Option(
        "--jobs", help="Worker processes (local pool size, or LocalCluster workers).", min=1)
    ] = 2,
    config: ConfigOpt = None,
    sets: SetOpt = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed recorded with every run.")] = 0,
) -> None:
    """Replay every combination of parameter values × planners × trials, streaming results to
    OUT/results.jsonl as they finish. Rerunning the same command resumes: finished keys are
    skipped, never duplicated. Report on it with `dodgelab report ablation --from-results
    OUT/results.jsonl`.
    """
    from dodgelab.cli import note_kernel_compiles, outputs_final, resume_gc
    from dodgelab.runner import tune_malloc
    from dodgelab.sweep import run_sweep
    from dodgelab.systems import check_planner

    tune_malloc()  # this process replays too (and its forked workers inherit it)
    pl = _split_list(planners, "--planners")
    cfg = _load_config(config, sets)
    for p in pl:
        check_planner(p, "papt-uad", cfg)
    if executor == "local":  # this process replays (its forked workers inherit the stack)
        from dodgelab.runner import import_replay_stack

        import_replay_stack(outputs=False)  # a sweep's tasks write no run folder
        note_kernel_compiles()  # a cold kernel cache: one line before the first compile
    # the console script held the cyclic GC while the stack was imported; frozen before
    # the workers are forked, those objects are never scanned again (nor copied-on-write)
    resume_gc()
    prog, update = _progress_bar("sweep")
    with prog:  # type: ignore[attr-defined]
        res = run_sweep(list(inputs), list(param or []), pl, out_dir, executor=executor,
                        scheduler=scheduler, jobs=jobs, progress=update, config=cfg,
                        seed=seed, command=_command(), pause=prog.paused)  # type: ignore[attr-defined]
    from dodgelab.cli import out

    out.print(f"{res.ran} run, {res.skipped} already done, {res.total} in the grid "
              f"({res.failed} failed) -> {res.path}")
    if res.failed:
        from dodgelab.errors import TrialsFailedError

        raise TrialsFailedError(f"{res.failed} run(s) failed; their lines in {res.path} carry "
                                "'error'")
    if executor == "local":
        # results.jsonl and sweep.json are closed and in place, the workers joined: the
        # interpreter's teardown (~0.1 s, serial) may be skipped (``cli.script``). Dask's
        # client and cluster keep the normal exit (their threads and finalizers).
        outputs_final()


def register(app: typer.Typer) -> None:
    """Add ``report ablation`` (a ``report`` group) and ``sweep`` to the main app.

    Equivalent to::

        report_app = typer.Typer(help=..., no_args_is_help=True, epilog=REPORT_EPILOG)
        report_app.command("ablation", epilog=REPORT_ABLATION_EPILOG)(report_ablation)
        app.add_typer(report_app, name="report")
        app.command("sweep", epilog=SWEEP_EPILOG)(sweep)
    """
    report_app = typer.Typer(help="Reports from replay and sweep results (tables, grids, "
                                  "figures, HTML).", no_args_is_help=True,
                             epilog=REPORT_EPILOG)
    report_app.command("ablation", epilog=REPORT_ABLATION_EPILOG)(report_ablation)
    app.add_typer(report_app, name="report")
    app.command("sweep", epilog=SWEEP_EPILOG)(sweep)
