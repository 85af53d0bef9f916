"""The ``dodgelab`` command line: thin — parses options, calls library functions.

Every user error is a :class:`dodgelab.errors.DodgelabError`, printed as one red line
on stderr with a documented exit code (see :mod:`dodgelab.errors`).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from dodgelab.errors import DodgelabError, UsageError

app = typer.Typer(
    name="dodgelab",
    help="Lab bench for UAVs dodging human-thrown projectiles: read RGB-D + mocap "
         "recordings, rerun PAPT + UAD, score against mocap.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="rich",
)
out = Console(width=None if sys.stdout.isatty() else 160)
err = Console(stderr=True, soft_wrap=True)

TopicOpt = Annotated[list[str] | None, typer.Option(
    "--topic", help="Map a role to a topic, ROLE=TOPIC (repeatable); mocap4r2 bodies as "
                    "TOPIC#BODY.", show_default=False)]
ConfigOpt = Annotated[Path | None, typer.Option(
    "--config", help="TOML config file (see `dodgelab config`).", show_default=False)]
SetOpt = Annotated[list[str] | None, typer.Option(
    "--set", help="Override one parameter, SECTION.KEY=VALUE (repeatable).",
    show_default=False)]


def _config(config: Path | None, sets: list[str] | None):
    from dodgelab.config import load_config

    return load_config(config, sets)


def _topics(items: list[str] | None) -> dict[str, str]:
    from dodgelab.log.topics import parse_topic_overrides

    return parse_topic_overrides(items)


@app.command(epilog="Example: dodgelab info sample_logs/smoke/smoke_000.mcap --check")
def info(
    log: Annotated[Path, typer.Argument(help="A .mcap, a rosbag2 folder or a ROS 1 .bag.")],
    json_out: Annotated[bool, typer.Option("--json", help="Print machine-readable JSON.")] = False,
    check: Annotated[bool, typer.Option(
        "--check", help="Decode every message of every mapped role (a log doctor).")] = False,
    topic: TopicOpt = None,
    strict: Annotated[bool, typer.Option(
        "--strict", help="Fail (exit 5) on any damage instead of recovering.")] = False,
    config: ConfigOpt = None,
) -> None:
    """Show topics, types, counts, rates, duration, roles, gaps and clock hints of a log."""
    from dodgelab.log import open_recording
    from dodgelab.log.inspect import info as info_fn

    cfg = _config(config, None)
    rec = open_recording(log, topics=_topics(topic), config=cfg.log, strict=strict)
    res = info_fn(rec, check=check)
    if json_out:
        print(json.dumps(res, indent=2, sort_keys=True, default=str))
    else:
        _print_info(res)
    if res["damage"]["damaged"]:
        err.print(f"[yellow]warning:[/] {log}: {res['damage']['summary']}")


def _print_info(res: dict) -> None:
    out.print(f"[bold]{res['path']}[/]  ({res['format']})  duration {res['duration_s']:.3f} s, "
              f"{res['messages']} messages")
    t = Table(show_edge=False)
    for c in ("topic", "type", "count", "rate Hz", "role"):
        t.add_column(c)
    role_of = {}
    for r, tp in res["roles"].items():
        role_of.setdefault(tp.split("#")[0], []).append(r)
    for tp in res["topics"]:
        t.add_row(tp["name"], tp["type"], str(tp["count"]), f"{tp['rate_hz']:.2f}",
                  ",".join(role_of.get(tp["name"], [])))
    out.print(t)
    if res["missing_roles"]:
        out.print(f"roles not found: {', '.join(res['missing_roles'])} "
                  "(map with --topic ROLE=TOPIC)")
    for role, g in res["gaps"].items():
        if g["count"]:
            out.print(f"gaps in {role}: {g['count']} ({g['dropped_frames']} dropped frames, "
                      f"largest {g['largest_ms']} ms)")
    clk = res["clock"]
    if "camera_vs_mocap_ms" in clk:
        out.print(f"clock hint: (log - stamp) camera {clk['log_minus_stamp_ms'].get('rgb')} ms,"
                  f" mocap {clk['log_minus_stamp_ms'].get('uav')} ms "
                  f"-> camera vs mocap {clk['camera_vs_mocap_ms']} ms")
    if "check" in res:
        for role, c in res["check"].items():
            out.print(f"check {role}: {c['decoded']} decoded, {c['failed']} failed")
        for role in ("rgb", "depth"):
            im = res["images"].get(role)
            if im:
                extra = f", valid {im['valid_fraction']:.1%}" if "valid_fraction" in im else ""
                out.print(f"{role}: {', '.join(im['sizes'])} {', '.join(im['encodings'])}{extra}")
        for role, e in res["images"].get("errors", {}).items():
            out.print(f"[red]{role}[/]: {e}")


@app.command(epilog="Example: dodgelab synth --suite smoke --seed 1 --out /tmp/smoke --jobs 2")
def synth(
    out_dir: Annotated[Path, typer.Option("--out", help="Output folder (created).")],
    suite: Annotated[str | None, typer.Option(
        "--suite", help="Suite name (smoke, ablation30, grid, robustness, tracking) or a "
                        "suite JSON file.")] = None,
    scenario: Annotated[Path | None, typer.Option(
        "--scenario", help="One scenario TOML file instead of a suite.")] = None,
    seed: Annotated[int, typer.Option("--seed", help="Suite seed.")] = 1,
    jobs: Annotated[int, typer.Option("--jobs", help="Worker processes.")] = 1,
    transport: Annotated[str | None, typer.Option(
        "--transport", help="Image transport: raw or compressed (default: the suite's).")
    ] = None,
) -> None:
    """Write synthetic recordings (ROS 2 MCAP, as a real rig writes) with ground truth."""
    from dodgelab.synth import suites

    if (suite is None) == (scenario is None):
        raise UsageError("give exactly one of --suite NAME or --scenario FILE.toml")
    if scenario is not None:
        path = suites.synth_scenario(scenario, out_dir)
        out.print(f"wrote {path}")
        return
    from rich.progress import BarColumn, Progress, TimeRemainingColumn

    with Progress("[progress.description]{task.description}", BarColumn(),
                  "{task.completed}/{task.total}", TimeRemainingColumn(), console=err,
                  transient=True) as prog:
        task = prog.add_task(f"synth {suite}", total=None)

        def progress(done: int, total: int) -> None:
            prog.update(task, completed=done, total=total)

        kwargs = {"transport": transport} if transport else {}
        index = suites.synth_suite(suite, seed, out_dir, jobs=jobs, progress=progress, **kwargs)
    out.print(f"wrote {index}")


@app.command(epilog="Example: dodgelab bench --only read --json")
def bench(
    only: Annotated[list[str] | None, typer.Option(
        "--only", help="Run only this benchmark (repeatable).")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
    quick: Annotated[bool, typer.Option("--quick", help="Fewer repetitions.")] = False,
) -> None:
    """Run the project's benchmarks and print figures (p50/p95 ms, ratios)."""
    from dodgelab.bench import BenchContext, load_all

    registry = load_all()
    names = list(registry)
    if only:
        unknown = [n for n in only if n not in registry]
        if unknown:
            raise UsageError(f"unknown benchmark(s) {', '.join(unknown)}; known: "
                             f"{', '.join(names)}")
        names = list(only)
    ctx = BenchContext(quick=quick)
    results = {}
    for n in names:
        if not json_out:
            err.print(f"running {n} ...")
        results[n] = registry[n](ctx)
    if json_out:
        print(json.dumps({"benchmarks": results}, indent=2, sort_keys=True))
        return
    t = Table(show_edge=False)
    for c in ("benchmark", "p50 ms", "p95 ms", "n", "other"):
        t.add_column(c)
    for n, r in results.items():
        other = ", ".join(f"{k}={_fmt(v)}" for k, v in r.items()
                          if k not in ("p50_ms", "p95_ms", "n"))
        t.add_row(n, _fmt(r.get("p50_ms")), _fmt(r.get("p95_ms")), str(r.get("n")), other)
    out.print(t)


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


@app.command("config", epilog="Example: dodgelab config --set threat.alpha=1.0 --json")
def config_cmd(
    config: ConfigOpt = None,
    sets: SetOpt = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Show every parameter with its value, provenance (paper/assumed) and reason."""
    from dodgelab.config import describe

    cfg = _config(config, sets)
    rows = describe(cfg)
    if json_out:
        print(json.dumps({"config_hash": cfg.hash(), "parameters": rows}, indent=2,
                         default=str))
        return
    t = Table(show_edge=False)
    for c in ("parameter", "value", "provenance", "why"):
        t.add_column(c)
    for r in rows:
        t.add_row(r["name"], str(r["value"]), r["provenance"], r["why"])
    out.print(t)
    out.print(f"config hash {cfg.hash()}")


def main() -> None:
    """Console-script entry point: run the app, turning user errors into one line."""
    try:
        app(standalone_mode=False)
    except DodgelabError as exc:
        err.print(f"[red]error:[/] {exc}", highlight=False, soft_wrap=True)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        err.print("[red]interrupted[/]")
        sys.exit(130)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except Exception as exc:  # click usage errors
        import click

        if isinstance(exc, click.exceptions.ClickException):
            exc.show()
            sys.exit(2)
        if isinstance(exc, click.exceptions.Abort):
            sys.exit(130)
        raise


if __name__ == "__main__":
    main()
