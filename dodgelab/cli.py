"""The ``dodgelab`` command line: thin — parses options, calls library functions.

Every user error is a :class:`dodgelab.errors.DodgelabError`, printed as one red line
on stderr with a documented exit code (see :mod:`dodgelab.errors`).
"""


import json
import os
import re
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any, get_args

import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

from dodgelab.errors import DodgelabError, UsageError

app = typer.Typer(
    name="dodgelab",
    help="Lab bench for UAVs dodging human-thrown projectiles: read RGB-D + mocap "
         "recordings, rerun PAPT + UAD, score against mocap.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="markdown",
)
def _plain_flag_types() -> None:
    """typer 0.29 prints a ``<bool>`` type beside every flag: flags take no value, so their
    help shows none (an option with a value keeps its type, a repeatable one the type of
    one value)."""
    from typer.core import TyperArgument, TyperOption

    shown = TyperOption.display_type_rich

    def display(self: TyperOption, ctx: object) -> str | None:
        if getattr(self, "is_flag", False):
            return None
        text = shown(self, ctx)
        # a repeatable option shows the type of one value (<str>, not <list[str]>)
        m = re.fullmatch(r"<list\[(.+)\]>", text or "")
        return f"<{m.group(1).lower()}>" if m else text  # <path>, as a single Path shows

    def display_argument(self: TyperArgument, ctx: object) -> str | None:
        return None  # an argument's name already says what it is

    TyperOption.display_type_rich = display  # type: ignore[method-assign]
    TyperArgument.display_type_rich = display_argument  # type: ignore[method-assign]


_plain_flag_types()

_MISS = object()
_INT = re.compile(r"-?(0|[1-9][0-9]{0,17})")
_FLOAT = re.compile(r"-?[0-9]{1,15}(\.[0-9]{1,15})?")


def _lean_value(annotation: object, info: Any, value: object) -> object:
    """``value`` converted as typer's pydantic adapter would, for the plain cases dodgelab's
    options use (a str, a Path, a decimal int or float within the bounds, lists of them);
    :data:`_MISS` for anything else, which then goes to typer's own adapter."""
    if annotation is Path and isinstance(value, Path):
        return value
    if isinstance(annotation, type) and type(value) is annotation:
        if annotation in (int, float) and not (
                (info.min is None or value >= info.min) and (info.max is None
                                                              or value <= info.max)):
            return _MISS
        return value  # a default of the right type, or a str for a str option
    if type(value) is not str:
        return _MISS
    if annotation is Path:
        return Path(value) if value and "\0" not in value else _MISS
    if annotation is int and _INT.fullmatch(value):
        got: object = int(value)
    elif annotation is float and _FLOAT.fullmatch(value):
        got = float(value)
    else:
        return _MISS
    if (info.min is not None and got < info.min) or (info.max is not None and got > info.max):
        return _MISS  # out of bounds: typer's adapter words the error
    return got


def _lean_coercion() -> None:
    """typer 0.29 coerces every option value through a pydantic ``TypeAdapter``: importing
    pydantic and building the adapters costs ~0.2 s of CPU per command. The plain values
    dodgelab's options take are converted here directly (same results: tested against the
    adapter); anything else, and every value the direct path rejects, goes to typer's
    adapter, so error messages stay typer's own."""
    import typer._coercion as co
    from typer._param_types import coerce_cli_path
    from typer.core import _TyperParameter

    plain = (str, int, float, bool, Path)

    class Lean(co.RuntimeParam):
        def _coerce_value(self, value: Any, param: Any, ctx: Any) -> Any:
            ann, info = self.annotation, self.parameter_info
            leaf = get_args(ann)[0] if getattr(ann, "__origin__", None) is list else None
            if leaf is not None and isinstance(value, (list, tuple)):
                got = [_lean_value(leaf, info, v) for v in value]
                got = _MISS if any(g is _MISS for g in got) else got
            elif leaf is None:
                got = _lean_value(ann, info, value)
            else:
                got = _MISS
            if got is _MISS:
                return co.build_runtime_param(param.type_descriptor)._coerce_value(
                    value, param=param, ctx=ctx)
            if Path in (ann, leaf):  # typer's own stat/readability checks on the Path
                if isinstance(got, list):
                    return [coerce_cli_path(g, info, path_type=Path, param=param, ctx=ctx)
                            for g in got]
                return coerce_cli_path(got, info, path_type=Path, param=param, ctx=ctx)
            return got

    def eligible(desc: Any) -> bool:
        ann, info = desc.annotation, desc.parameter_info
        if getattr(ann, "__origin__", None) is list:
            args = get_args(ann)
            ann = args[0] if len(args) == 1 else None
        return (ann in plain and desc.file_annotation is None and info.parser is None
                and not info.clamp and getattr(info, "click_type", None) is None
                and (ann is Path or info.path_type is None))

    original = _TyperParameter.get_runtime_param

    def get_runtime_param(self: Any) -> Any:
        if self._runtime_param is None and eligible(self.type_descriptor):
            d = self.type_descriptor
            self._runtime_param = Lean(parameter_info=d.parameter_info, annotation=d.annotation)
        return original(self)

    _TyperParameter.get_runtime_param = get_runtime_param  # type: ignore[method-assign]


_lean_coercion()


out = Console(width=None if sys.stdout.isatty() else 160, soft_wrap=not sys.stdout.isatty(),
              highlight=False, markup=False)
err = Console(stderr=True, soft_wrap=True, highlight=False, markup=False)
#: Without a terminal, a long single step reports that it is still running this often (s).
PLAIN_EVERY_S = 5.0


def interactive() -> bool:
    """A rich progress bar only on a terminal outside CI; otherwise plain lines."""
    return sys.stderr.isatty() and not os.environ.get("CI")


class Progress:
    """Progress on stderr for a command: a rich bar (terminal) or plain lines.

    Plain mode (stderr not a terminal, or ``CI`` set) prints one line per finished item
    (``what: done/total item (elapsed s)``) and, while a step runs, a line every
    :data:`PLAIN_EVERY_S` seconds; lines are never wrapped.
    """

    def __init__(self, what: str, total: int | None = None) -> None:
        self.what, self.total, self.done = what, total, 0
        self.t0 = time.monotonic()
        self._bar: Any = None
        self._stop = threading.Event()
        self._beat: threading.Thread | None = None

    def __enter__(self) -> "Progress":
        if interactive():
            from rich.progress import BarColumn, SpinnerColumn, TimeElapsedColumn
            from rich.progress import Progress as Bar

            self._bar = Bar(SpinnerColumn(), "[progress.description]{task.description}",
                            BarColumn(), "{task.completed}/{task.total}", TimeElapsedColumn(),
                            console=err, transient=True)
            self._bar.__enter__()
            self._task = self._bar.add_task(self.what, total=self.total)
        else:
            self._start_beat()
        return self

    def _start_beat(self) -> None:
        self._stop = threading.Event()
        self._beat = threading.Thread(target=self._heartbeat, daemon=True)
        self._beat.start()

    @contextmanager
    def paused(self) -> Iterator[None]:
        """This progress without its background thread — the rich bar's refresh thread or
        the plain heartbeat — stopped and joined while the body runs (the runner forks its
        workers there), then started again."""
        bar, beat = self._bar, self._beat
        if bar is not None:
            refresher = getattr(bar.live, "_refresh_thread", None)
            bar.stop()
            if refresher is not None:
                refresher.join()
        elif beat is not None:
            self._stop.set()
            beat.join()
        try:
            yield
        finally:
            if bar is not None:
                bar.start()
            elif beat is not None:
                self._start_beat()

    def _heartbeat(self) -> None:
        while not self._stop.wait(PLAIN_EVERY_S):
            self._line(f"{self.what}: running ({self._elapsed()})")

    def _elapsed(self) -> str:
        return f"{time.monotonic() - self.t0:.1f} s"

    def _line(self, text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    def update(self, done: int, total: int | None = None, item: str | None = None) -> None:
        """``done`` of ``total`` items finished, the last one ``item``."""
        self.done, self.total = done, total if total is not None else self.total
        if self._bar is not None:
            self._bar.update(self._task, completed=done, total=self.total)
            return
        of = f"/{self.total}" if self.total is not None else ""
        self._line(f"{self.what}: {done}{of}{' ' + item if item else ''} done "
                   f"({self._elapsed()})")

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._bar is not None:
            self._bar.__exit__(*exc)



def say(console: Console, label: str, style: str, message: object) -> None:
    """Print ``label: message`` with the label styled and the message literal (no rich
    markup: paths, exception text and ``[...]`` in a message print as they are)."""
    console.print(Text.assemble((f"{label}:", style), " ", str(message)), soft_wrap=True)


def warn(message: object) -> None:
    """One literal warning line on stderr."""
    say(err, "warning", "yellow", message)

#: Printed once when a command first compiles one of dodgelab's cached numba kernels:
#: the kernel cache is cold (a fresh install, or a kernel's source changed).
COMPILE_NOTE = ("compiling numba kernels that are not in the cache yet (up to ~40 s of CPU "
                "on a first run; later runs load them from the cache)")
_compile_note_on = False


def note_kernel_compiles(prefix: str = "dodgelab.") -> None:
    """Print :data:`COMPILE_NOTE` once on stderr when this process starts compiling a
    numba kernel of a module under ``prefix`` that caches its compiled code and was not
    found in that cache (numba's ``numba:compile`` event fires only on a cache miss, so
    a warm cache costs nothing and prints nothing). Forked workers stay silent (the note
    is this process's); a no-op unless numba is already imported (by the planner's
    stack), and on a second call."""
    global _compile_note_on
    if _compile_note_on or "numba" not in sys.modules:
        return
    try:
        from numba.core import event
    except ImportError:  # pragma: no cover - numba is a dependency
        return
    pid = os.getpid()

    class FirstCompile(event.Listener):
        done = False

        def on_start(self, ev: Any) -> None:
            if self.done or os.getpid() != pid:
                return
            disp = (getattr(ev, "data", None) or {}).get("dispatcher")
            module = getattr(getattr(disp, "py_func", None), "__module__", None) or ""
            cache = getattr(disp, "_cache", None)
            if not module.startswith(prefix) or cache is None \
                    or type(cache).__name__ == "NullCache":  # njit without cache=True
                return
            self.done = True
            say(err, "note", "yellow", COMPILE_NOTE)

        def on_end(self, ev: Any) -> None:
            return None

    event.register("numba:compile", FirstCompile())
    _compile_note_on = True


def _version(value: bool) -> None:
    if value:
        from dodgelab import __version__

        print(f"dodgelab {__version__}")
        raise typer.Exit(0)


@app.callback(epilog="Example: dodgelab replay sample_logs/smoke --planner uad --out out/smoke")
def _root(
    version: Annotated[bool, typer.Option(
        "--version", help="Print the version and exit.", callback=_version,
        is_eager=True)] = False,
) -> None:
    """Lab bench for UAVs dodging human-thrown projectiles: read RGB-D + mocap recordings,
    rerun PAPT + UAD, score against mocap."""


TopicOpt = Annotated[list[str] | None, typer.Option(
    "--topic", help="Map a role to a topic, ROLE=TOPIC (repeatable); mocap4r2 bodies as "
                    "TOPIC#BODY.", show_default=False)]
JsonOpt = Annotated[bool, typer.Option(
    "--json", help="Print machine-readable JSON on stdout (instead of tables).")]
JsonOutOpt = Annotated[Path | None, typer.Option(
    "--json-out", help="Also write that JSON to FILE.", metavar="FILE")]


def emit_json(obj: object, to_stdout: bool, path: Path | None) -> None:
    """The command's JSON: on stdout with ``--json``, into ``path`` with ``--json-out``."""
    text = json.dumps(_no_nan(obj), indent=2, sort_keys=True, default=_jsonable,
                      allow_nan=False) + "\n"  # valid JSON: null, never NaN
    if path is not None:
        from dodgelab.sim.batch import atomic_write

        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, text)
    if to_stdout:
        sys.stdout.write(text)


ConfigOpt = Annotated[Path | None, typer.Option(
    "--config", help="TOML config file (see `dodgelab config`).", show_default=False)]
SetOpt = Annotated[list[str] | None, typer.Option(
    "--set", help="Override one parameter, SECTION.KEY=VALUE (repeatable).",
    show_default=False)]


MountOpt = Annotated[str | None, typer.Option(
    "--mount", help="Camera mount for a bag without /tf_static: X,Y,Z[,QX,QY,QZ,QW] "
                    "(metres; camera frame in the mocap body's frame; default rotation: a "
                    "forward-looking optical frame). Same as [log.camera_mount].",
    show_default=False)]


def _config(config: Path | None, sets: list[str] | None, mount: str | None = None):
    from dodgelab.config import load_config

    return load_config(config, sets, mount)


def _topics(items: list[str] | None) -> dict[str, str]:
    from dodgelab.log.topics import parse_topic_overrides

    return parse_topic_overrides(items)


@app.command(epilog="Example: dodgelab info sample_logs/smoke/smoke-0000.mcap --check")
def info(
    log: Annotated[Path, typer.Argument(help="A .mcap, a rosbag2 folder or a ROS 1 .bag.")],
    json_out: JsonOpt = False,
    json_file: JsonOutOpt = None,
    check: Annotated[bool, typer.Option(
        "--check", help="Decode every message of every mapped role (a log doctor).")] = False,
    topic: TopicOpt = None,
    mount: MountOpt = None,
    strict: Annotated[bool, typer.Option(
        "--strict", help="Fail (exit 5) on any damage instead of recovering.")] = False,
    config: ConfigOpt = None,
) -> None:
    """Show topics, types, counts, rates, duration, roles, gaps and clock hints of a log."""
    from dodgelab.log import open_recording
    from dodgelab.log.inspect import info as info_fn
    from dodgelab.log.reader import logs_in

    cfg = _config(config, None, mount)
    logs = logs_in(log)
    if len(logs) == 1:
        res = _info_one(log, cfg, topic, strict, check, json_out, info_fn, open_recording)
        emit_json(res, json_out, json_file)
        return
    results, failed = [], []
    for one in logs:  # a folder of several logs: one summary each
        try:
            results.append(_info_one(one, cfg, topic, strict, check, json_out, info_fn,
                                     open_recording))
        except DodgelabError as exc:
            say(err, "error", "red", exc)
            failed.append(one.name)
    emit_json(results, json_out, json_file)
    if failed:
        from dodgelab.errors import TrialsFailedError

        raise TrialsFailedError(f"{len(failed)} of {len(logs)} log(s) in {log} failed: "
                                f"{', '.join(failed)}")


def _info_one(log: Path, cfg, topic, strict: bool, check: bool, json_out: bool, info_fn,
              open_recording) -> dict:
    """``info`` of one recording: print it (unless JSON) and its warning; raise on a
    decode failure under ``--check``."""
    rec = open_recording(log, topics=_topics(topic), config=cfg.log, strict=strict)
    res = info_fn(rec, check=check)
    if not json_out:
        _print_info(res)
    if res["damage"]["damaged"]:
        warn(f"{log}: {res['damage']['summary']}")
    for role, g in res["gaps"].items():
        if g.get("over_limit"):
            key = "camera_max_gap_ms" if role in ("rgb", "depth") else "pose_max_gap_ms"
            warn(f"{log}: a {role} gap of {g['largest_ms']:.0f} ms, over the "
                 f"{g['limit_ms']:g} ms limit (log.{key}): nothing was recorded for that long")
    bad = {r: c["failed"] for r, c in res.get("check", {}).items() if c["failed"]}
    if bad:
        from dodgelab.errors import EncodingError

        first = next(iter(res["images"].get("errors", {}).values()), "")
        raise EncodingError(
            f"{log}: messages failed to decode: "
            + ", ".join(f"{r} {n}/{n + res['check'][r]['decoded']}" for r, n in bad.items())
            + (f" (first error: {first})" if first else "")
            + "; check the roles' topics (--topic ROLE=TOPIC) and encodings")
    return res


def _print_info(res: dict) -> None:
    out.print(f"{res['path']}  ({res['format']})  duration {res['duration_s']:.3f} s, "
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
            say(out, role, "red", e)
        mt = res.get("mount")
        if mt and mt["root_frame"] is None:
            say(out, "camera mount", "red", f"tf_static has no chain to the camera frame "
                      f"{mt['camera_frame']}; frames get no camera pose")
        elif mt:
            out.print(f"camera mount: {mt['root_frame']} -> {mt['camera_frame']}, "
                      f"translation {mt['translation_m']} m, from "
                      f"{mt['tf_static_messages']} tf_static message(s)")
            if mt["late"]:
                warn(f"the last tf_static message comes "
                          f"{mt['last_tf_static_after_first_image_s']:.3f} s after the first "
                          "image, later than log.tf_static_wait_ms: earlier frames use a "
                          "partial mount")


@app.command(epilog="Example: dodgelab synth --suite smoke --seed 1 --out /tmp/smoke --jobs 2")
def synth(
    out_dir: Annotated[Path, typer.Option("--out", help="Output folder (created).")],
    suite: Annotated[str | None, typer.Option(
        "--suite", help="Suite name (smoke, ablation30, grid, gridtune, robustness, "
                        "robustness3, tracking, obstacles, baseline35, nothrow-tune) or a suite "
                        "JSON file.")] = None,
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
    if transport is not None and transport not in ("raw", "compressed"):
        raise UsageError(f"--transport {transport!r}: use raw or compressed")
    if scenario is not None:
        with Progress(f"synth {scenario.name}", 1) as one:
            path = suites.synth_scenario(scenario, out_dir)
            one.update(1, 1, path.name)
        out.print(f"wrote {path}")
        return
    with Progress(f"synth {suite}") as prog:

        def progress(done: int, total: int) -> None:
            prog.update(done, total)

        kwargs = {"transport": transport} if transport else {}
        index = suites.synth_suite(suite, seed, out_dir, jobs=jobs, progress=progress, **kwargs)
    out.print(f"wrote {index}")


@app.command(epilog="Example: dodgelab replay sample_logs/smoke --planner uad --out out/smoke")
def replay(
    logs: Annotated[list[Path], typer.Argument(
        help="Recordings: .mcap files, rosbag2 folders, ROS 1 .bag files, folders of them or "
             "a suite.json.")],
    planner: Annotated[str | None, typer.Option(
        "--planner", help="uad, uad-notemporal, uad-nospatial, hover, lu2022, or "
                          "module:Class [default: the system's planner].")] = None,
    system: Annotated[str, typer.Option(
        "--system", help="papt-uad (keypoints + PAPT + UAD) or lu2022 (the baseline: "
                         "ball detection + 3D-SORT + its planner, reimplemented).")
    ] = "papt-uad",
    keypoints: Annotated[str, typer.Option(
        "--keypoints", help="Keypoint source: recorded (the log's topic) or rtmpose.")
    ] = "recorded",
    pose_model: Annotated[Path | None, typer.Option(
        "--pose-model", help="RTMPose ONNX file (with --keypoints rtmpose).")] = None,
    det_model: Annotated[Path | None, typer.Option(
        "--det-model", help="Optional YOLOX/RTMDet person detector ONNX file.")] = None,
    ball_model: Annotated[Path | None, typer.Option(
        "--ball-model", help="ONNX ball detector for --system lu2022 (see README).")] = None,
    config: ConfigOpt = None,
    sets: SetOpt = None,
    out_dir: Annotated[Path, typer.Option("--out", help="Output folder.")] = Path("out/replay"),
    rerun: Annotated[bool, typer.Option(
        "--rerun/--no-rerun", help="Also write replay.rrd (Rerun).")] = True,
    seed: Annotated[int, typer.Option("--seed", help="Seed recorded with the run.")] = 0,
    topic: TopicOpt = None,
    mount: MountOpt = None,
    jobs: Annotated[int, typer.Option("--jobs", help="Trials replayed in parallel.")] = 1,
    latency: Annotated[str | None, typer.Option(
        "--latency", help="model (deterministic, default) or measured.")] = None,
    strict: Annotated[bool, typer.Option(
        "--strict", help="Fail on any damage in a recording.")] = False,
    json_out: JsonOpt = False,
    json_file: JsonOutOpt = None,
) -> None:
    """Replay recordings closed-loop with a planner and score the dodge against mocap.

    Writes DIR/result.json, DIR/outputs.mcap and DIR/replay.rrd for one log; for several
    logs, a folder or a suite, one folder per trial plus DIR/results.jsonl.
    """
    from dodgelab.sim.batch import collect_trials, replay_to_dir
    from dodgelab.systems import check_planner

    extra = list(sets or [])
    if latency:
        extra.append(f'sim.latency="{latency}"')
    if ball_model is not None:
        if system != "lu2022":
            raise UsageError("--ball-model only applies with --system lu2022")
        if not ball_model.is_file():
            from dodgelab.errors import InputNotFoundError

            raise InputNotFoundError(f"--ball-model {ball_model}: no such file")
        extra.append(f'baseline.ball_model="{ball_model}"')
    cfg = _config(config, extra, mount)
    kopts = _keypoint_options(keypoints, pose_model, det_model)
    specs = collect_trials(list(logs))
    from dodgelab.config import check_trial_id

    for sp in specs:  # a suite's trial ids name output folders: they stay inside --out
        check_trial_id(sp.trial, str(sp.log.parent))
    check_planner(planner, system, cfg)
    note_kernel_compiles()  # a cold kernel cache: one line before the long first compile
    resume_gc()  # the planner's stack is loaded: what follows is the replay's own
    if len(specs) == 1 and len(logs) == 1 and logs[0].suffix != ".json" and (
            not logs[0].is_dir() or (logs[0] / "metadata.yaml").is_file()):  # one log
        with Progress(f"replay {planner}" if planner else "replay", 1) as prog:
            res = replay_to_dir(specs[0].log, out_dir, planner=planner, keypoints=keypoints,
                                config=cfg, topics=_topics(topic), seed=seed, rerun=rerun,
                                strict=strict, keypoint_options=kopts, trial=specs[0].trial,
                                system=system)
            prog.update(1, 1, specs[0].trial)
        emit_json({"results": [res]}, json_out, json_file)
        if not json_out:
            _print_results([res])
            out.print(f"results in {out_dir}/ (result.json, outputs.mcap"
                      + (f", replay.rrd); view: rerun {out_dir}/replay.rrd" if rerun else ")"))
        if res.get("error"):
            from dodgelab.errors import TrialsFailedError

            raise TrialsFailedError(f"{specs[0].trial}: {res['error']}")
        return
    from dodgelab.runner import replay_batch  # the pool is for several trials only

    with Progress(f"replay {planner}" if planner else "replay", len(specs)) as prog:
        path = replay_batch(specs, out_dir, planner=planner, keypoints=keypoints, config=cfg,
                            topics=_topics(topic), seed=seed, rerun=rerun, jobs=jobs,
                            strict=strict, keypoint_options=kopts, system=system,
                            progress=lambda d, t: prog.update(d, t, specs[d - 1].trial),
                            pause=prog.paused)  # workers fork with one thread
    results = [json.loads(line) for line in path.read_text().splitlines()]
    emit_json({"results": results}, json_out, json_file)
    if not json_out:
        _print_results(results)
        out.print(f"results in {path} and {out_dir}/<trial>/")
    failed = [r for r in results if r.get("error")]
    if failed:
        from dodgelab.errors import TrialsFailedError

        raise TrialsFailedError(f"{len(failed)} of {len(results)} trial(s) failed to replay; "
                                f"first: {failed[0]['trial']}: {failed[0]['error']}")


def _keypoint_options(keypoints: str, pose_model: Path | None, det_model: Path | None) -> dict:
    if keypoints == "rtmpose":
        if pose_model is None:
            raise UsageError("--keypoints rtmpose needs --pose-model FILE.onnx (nothing is "
                             "downloaded)")
        return {"pose_model": pose_model, "det_model": det_model}
    if pose_model is not None or det_model is not None:
        raise UsageError("--pose-model/--det-model only apply with --keypoints rtmpose")
    return {}


def _print_results(results: list[dict]) -> None:
    t = Table(show_edge=False)
    for c in ("trial", "planner", "d_min m", "success", "risk s", "release s", "note"):
        t.add_column(c)
    for r in results:
        ev = r.get("events", {})
        d = r.get("d_min_m")
        sc = r.get("scoring") or {}
        note = r.get("error") or (sc.get("reason") or "")
        if sc.get("status") not in (None, "scored", "replay_error"):
            note = f"unscored: {sc['status']}"
        elif r.get("success") is False and sc.get("failure"):  # why a scored trial failed
            note = f"{sc['failure']}; {note}" if note else str(sc["failure"])
        t.add_row(r["trial"], r["planner"], "-" if d is None else f"{d:.3f}",
                  {True: "yes", False: "no", None: "n/a"}[r.get("success")],
                  _fmt(ev.get("risk_detected")), _fmt(ev.get("release")), note[:60])
    out.print(t)
    for r in results:
        dmg = (r.get("recording") or {}).get("damage")
        if dmg:
            warn(f"{r['trial']}: damaged recording, scored on what "
                      f"was recovered: {dmg}")
        rc = r.get("recording") or {}
        if rc.get("frame_gap_flagged"):
            warn(f"{r['trial']}: no camera frame for {rc['largest_frame_gap_ms']:.0f} ms "
                 "(over log.camera_max_gap_ms): perception was blind that long")
        if (r.get("scoring") or {}).get("gap_flagged"):
            warn(f"{r['trial']}: {r['scoring']['reason']}")
        fa = [x["t"] for x in r.get("triggers") or [] if x.get("released_within_s") is None]
        if fa:
            out.print(f"{r['trial']}: {len(fa)} false alarm(s) (risk trigger with no release "
                      f"within scoring.false_alarm_window_s) at "
                      + ", ".join(f"{t:.2f} s" for t in fa))
    scored = [r for r in results if r.get("success") is not None and not r.get("error")]
    errors = sum(1 for r in results if r.get("error"))
    unscored = len(results) - len(scored) - errors
    if len(results) > 1 and scored:
        n = sum(1 for r in scored if r["success"])
        out.print(f"success {n}/{len(scored)} scored ({n / len(scored):.1%}); {unscored} "
                  f"unscored and {errors} error(s) excluded")


def _table2_baseline(data, cfg, t0_ns: int) -> dict | None:
    """Run the baseline ball perception over the frames: Table II's two figures."""
    import numpy as np

    from dodgelab.perception.ball import LABEL as BASELINE_LABEL
    from dodgelab.perception.ball import BallPerception

    if not data.frames or data.frames[0].rgb is None:
        return {"effective_distance_m": None, "time_cost_ms_p50": None,
                "note": "no colour stream", "label": BASELINE_LABEL}
    from dodgelab.metrics.scoring import release_from_track, true_detections
    from dodgelab.sim.replay import projectile_track

    bp = BallPerception(cfg.baseline, t0_ns)
    cost, frames = [], []
    for f in data.frames:
        o = bp.step(f, None)
        cost.append(sum(o.timings_ms.values()))
        cam = None if f.T_world_cam is None else np.asarray(f.T_world_cam)[:3, 3]
        frames.append((o.t, o.t, np.array([d.p_world for d in o.lifted], float).reshape(-1, 3),
                       cam))
    # the effective distance counts only detections of the real projectile in flight
    pt, pp, _src = projectile_track(data, t0_ns)
    sc = cfg.scoring
    rel = (min(r["t_ns"] for r in data.gt.releases) - t0_ns) * 1e-9 if data.gt.releases \
        else release_from_track(pt, pp, cfg.threat.gravity, sc.release_speed_mps,
                                sc.release_window_s, sc.release_fit_m, sc.release_accel_mps2)
    det = true_detections(frames, pt, pp, rel, sc.true_detection_m)
    return {"effective_distance_m": det.range_m,
            "time_cost_ms_p50": float(np.percentile(cost, 50)),
            "time_cost_ms_mean": float(np.mean(cost)),
            "detections_3d": int(sum(len(x[2]) for x in frames)),
            "true_detection_frames": det.true_frames,
            "false_positive_detections": det.false_positive_tracks,
            "label": BASELINE_LABEL}


def _perceive(log: Path, keypoints: str, pose_model: Path | None, det_model: Path | None,
              cfg, topic: list[str] | None, strict: bool, keep_rgb: bool = False):
    """Read ``log`` and attach keypoints from the chosen source to every frame."""
    from dodgelab.log import open_recording
    from dodgelab.perception.keypoints.registry import get_keypoint_source

    rec = open_recording(log, topics=_topics(topic), config=cfg.log, strict=strict)
    rec.require(["depth", "camera_info", "uav", "tf_static"])
    if keypoints == "recorded":
        rec.require(["keypoints"])
    source = get_keypoint_source(keypoints, **_keypoint_options(keypoints, pose_model,
                                                                 det_model))
    source.reset()
    data = rec.read(decode_rgb=keypoints != "recorded" or keep_rgb)
    for f in data.frames:
        f.keypoints = source(f)
        if not keep_rgb:
            f.rgb = None
    return rec, data


@app.command(epilog="Example: dodgelab metrics sample_logs/tracking.mcap "
                    "--json-out metrics.json")
def metrics(
    log: Annotated[Path, typer.Argument(help="A recording with the wrist mocap marker.")],
    keypoints: Annotated[str, typer.Option(
        "--keypoints", help="Keypoint source: recorded or rtmpose.")] = "recorded",
    pose_model: Annotated[Path | None, typer.Option(
        "--pose-model", help="RTMPose ONNX file (with --keypoints rtmpose).")] = None,
    det_model: Annotated[Path | None, typer.Option(
        "--det-model", help="Optional person detector ONNX file.")] = None,
    joint: Annotated[str, typer.Option(
        "--joint", help="COCO-17 joint scored against the wrist marker.")] = "right_wrist",
    json_out: JsonOpt = False,
    json_file: JsonOutOpt = None,
    t_max_diff: Annotated[float, typer.Option(
        "--t-max-diff", help="Association tolerance, s (evo's --t_max_diff).")] = 0.01,
    t_offset: Annotated[float, typer.Option(
        "--t-offset", help="Added to estimate stamps, s (evo's --t_offset).")] = 0.0,
    align: Annotated[str, typer.Option(
        "--align", help="none, or se3 (Umeyama over all pairs, evo's -a).")] = "none",
    topic: TopicOpt = None,
    mount: MountOpt = None,
    config: ConfigOpt = None,
    sets: SetOpt = None,
    strict: Annotated[bool, typer.Option("--strict", help="Fail on any damage.")] = False,
    baseline: Annotated[bool, typer.Option(
        "--baseline/--no-baseline", help="Also run the Lu 2022 ball perception for Table II "
                                         "(detection range and time cost side by side).")
    ] = True,
) -> None:
    """Score PAPT's 3D wrist tracking against mocap as §IV-B does (RMSE, MaxE, velocity)."""
    from dodgelab.metrics.report_tracking import run_tracking_metrics

    if align not in ("none", "se3"):
        raise UsageError(f"--align {align!r}: use none or se3")
    cfg = _config(config, sets, mount)
    with Progress(f"metrics {log.name}", 1) as prog:
        rec, data = _perceive(log, keypoints, pose_model, det_model, cfg, topic, strict,
                              keep_rgb=baseline)
        t0 = rec.t0_ns if rec.t0_ns is not None else 0
        table2 = _table2_baseline(data, cfg, t0) if baseline else None
        rec.require(["wrist"])
        t_rel = None
        if data.gt.releases:
            t_rel = (min(r["t_ns"] for r in data.gt.releases) - t0) * 1e-9
        res = run_tracking_metrics(data.frames, data.tracks, cfg, joint=joint,
                                   t_max_diff=t_max_diff, t_offset=t_offset, align=align,
                                   t0_ns=rec.t0_ns, t_release_s=t_rel)
        res = {"log": log.name, "keypoints": keypoints, "config_hash": cfg.hash(), **res}
        lat = res.get("latency_ms") or {}
        res["table2"] = {
            "papt": {"effective_distance_m": (res.get("detection") or {}).get("range_m"),
                     "time_cost_ms_p50": (lat.get("total") or {}).get("p50"),
                     "note": "after the keypoint network (recorded keypoints cost 0 here; add the "
                             "network's own time for rtmpose)" if keypoints == "recorded" else
                             "including the keypoint network"},
            "lu2022": table2,
        }
        prog.update(1, 1, log.name)
    emit_json(res, json_out, json_file)
    if not json_out:
        _print_metrics(res)


def _no_nan(o: object) -> object:
    """``o`` as plain JSON data: arrays as lists, NaN and infinities as None (null)."""
    import math

    import numpy as np

    if isinstance(o, dict):
        return {str(k): _no_nan(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_no_nan(v) for v in o]
    if isinstance(o, np.ndarray):
        return _no_nan(o.tolist())
    if isinstance(o, np.generic):
        return _no_nan(o.item())
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if o is None or isinstance(o, (bool, int, str)):
        return o
    return str(o)


def _jsonable(o: object) -> object:
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return str(o)


def _print_metrics(res: dict) -> None:
    pos, vel = res.get("position"), res.get("velocity")
    t = Table(show_edge=False, title=f"{res['log']}: {res['joint']} vs mocap "
                                     f"({res.get('pairs', 0)} pairs)")
    for c in ("metric", "value"):
        t.add_column(c)
    if pos:
        t.add_row("position RMSE m", _fmt(pos.get("rmse_m")))
        t.add_row("position MaxE m", _fmt(pos.get("max_m")))
        t.add_row("mean error x,y,z m", ", ".join(_fmt(x) for x in pos.get("mean_xyz_m", [])))
    if vel:
        t.add_row("velocity RMSE m/s", _fmt(vel.get("rmse_mps")))
        t.add_row("velocity MaxE m/s", _fmt(vel.get("max_mps")))
    cen = res.get("velocity_centred")
    if cen:
        t.add_row("velocity RMSE / MaxE m/s (centred)",
                  f"{_fmt(cen.get('rmse_mps'))} / {_fmt(cen.get('max_mps'))}")
    det = res.get("detection") or {}
    t.add_row("detection range m", _fmt(det.get("range_m")))
    for k in ("release_time", "prediction"):
        if res.get(k) is not None:
            t.add_row(k, json.dumps(res[k], default=_jsonable)[:70])
    for stage, v in (res.get("latency_ms") or {}).items():
        t.add_row(f"latency {stage} p50/p95 ms", f"{_fmt(v.get('p50'))} / {_fmt(v.get('p95'))}")
    t2 = res.get("table2") or {}
    if t2.get("lu2022"):
        b, p = t2["lu2022"], t2["papt"]
        t.add_row("Table II effective distance m", f"PAPT {_fmt(p['effective_distance_m'])} | "
                  f"Lu 2022* {_fmt(b['effective_distance_m'])}")
        t.add_row("Table II time cost ms (p50)", f"PAPT {_fmt(p['time_cost_ms_p50'])} | "
                  f"Lu 2022* {_fmt(b['time_cost_ms_p50'])}")
        if b.get("false_positive_detections") is not None:
            t.add_row("Lu 2022* detections (true frames / false positives)",
                      f"{b['true_detection_frames']} / {b['false_positive_detections']} "
                      "(effective distance: true detections only)")
    s = res.get("settings", {})
    t.add_row("settings", f"t_max_diff={s.get('t_max_diff')} t_offset={s.get('t_offset')} "
                          f"align={s.get('align')}")
    out.print(t)
    if t2.get("lu2022"):
        out.print(f"* {t2['lu2022']['label']}")


export_app = typer.Typer(help="Export recordings' estimates for other tools.",
                         no_args_is_help=True,
                         epilog="Example: dodgelab export tum sample_logs/tracking.mcap "
                                "--out out/tum")
app.add_typer(export_app, name="export")


@export_app.command("tum", epilog="Example: dodgelab export tum sample_logs/tracking.mcap "
                                  "--out out/tum && evo_ape tum out/tum/reference.tum "
                                  "out/tum/estimate.tum")
def export_tum(
    log: Annotated[Path, typer.Argument(help="A recording with the wrist mocap marker.")],
    out_dir: Annotated[Path, typer.Option("--out", help="Output folder.")],
    keypoints: Annotated[str, typer.Option(
        "--keypoints", help="Keypoint source: recorded or rtmpose.")] = "recorded",
    pose_model: Annotated[Path | None, typer.Option(
        "--pose-model", help="RTMPose ONNX file (with --keypoints rtmpose).")] = None,
    joint: Annotated[str, typer.Option("--joint", help="COCO-17 joint.")] = "right_wrist",
    topic: TopicOpt = None,
    mount: MountOpt = None,
    config: ConfigOpt = None,
) -> None:
    """Write estimate.tum (tracked joint) and reference.tum (mocap marker) for evo."""
    from dodgelab.export.tum import export_tracking
    from dodgelab.metrics.report_tracking import joint_track, run_papt

    cfg = _config(config, None, mount)
    with Progress(f"export tum {log.name}", 1) as prog:
        rec, data = _perceive(log, keypoints, pose_model, None, cfg, topic, False)
        rec.require(["wrist"])
        est = joint_track(run_papt(data.frames, cfg, rec.t0_ns), joint)
        out_dir.mkdir(parents=True, exist_ok=True)
        e, r = export_tracking(out_dir, est.t_ns, est.p, data.tracks["wrist"])
        prog.update(1, 1, log.name)
    out.print(f"wrote {e} ({len(est)} poses) and {r} ({len(data.tracks['wrist'])} poses)")


@app.command(epilog="Example: dodgelab view out/abl/runs/uad out/abl/runs/uad-notemporal "
                    "--trial smoke-0000 --out smoke-0000.rrd")
def view(
    run_dirs: Annotated[list[Path], typer.Argument(
        help="Replay folders (one trial's, or a batch's with --trial), one per arm.")],
    trial: Annotated[str | None, typer.Option(
        "--trial", help="The trial to show from batch folders.")] = None,
    out_file: Annotated[Path | None, typer.Option(
        "--out", help="The .rrd to write (default: TRIAL-side-by-side.rrd here, TRIAL "
                      "the trial's id).")] = None,
    spawn: Annotated[bool, typer.Option(
        "--spawn", help="Open it in the Rerun viewer afterwards.")] = False,
) -> None:
    """Show several arms of one trial side by side in one Rerun recording.

    Each arm's trace.npz goes under its own entity root (its planner, or its system),
    on one trial-time axis: one 3D view with every flown path, one plot per series and
    one event log with every arm.
    """
    from dodgelab.export.view import find_arms, write_side_by_side

    arms = find_arms(list(run_dirs), trial)
    tid = json.loads((arms[0].folder / "result.json").read_text(encoding="utf-8"))["trial"]
    path = out_file or Path(f"{tid}-side-by-side.rrd")
    write_side_by_side(arms, path)
    out.print(f"wrote {path} ({', '.join(a.label for a in arms)}); view: rerun {path}",
              soft_wrap=True)
    if spawn:
        import shutil
        import subprocess

        exe = shutil.which("rerun")
        if exe is None:
            warn("the rerun viewer is not installed (pip install rerun-sdk); open the file "
                 "yourself")
            return
        subprocess.Popen([exe, str(path)], start_new_session=True)  # noqa: S603


@app.command(epilog="Example: dodgelab bench --only read --json")
def bench(
    only: Annotated[list[str] | None, typer.Option(
        "--only", help="Run only this benchmark (repeatable).")] = None,
    json_out: JsonOpt = False,
    json_file: JsonOutOpt = None,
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
        try:
            results[n] = registry[n](ctx)
        except ImportError as exc:  # an optional dependency this benchmark needs
            why = (f"needs the optional module {exc.name!r}" if exc.name
                   else " ".join(str(exc).split()))
            results[n] = {"p50_ms": None, "p95_ms": None, "n": 0, "skipped": why}
            if not json_out:
                warn(f"{n} skipped: {results[n]['skipped']}")
    emit_json({"benchmarks": results}, json_out, json_file)
    if json_out:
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
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


@app.command("config", epilog="Example: dodgelab config --set threat.alpha=1.0 --json")
def config_cmd(
    config: ConfigOpt = None,
    sets: SetOpt = None,
    json_out: JsonOpt = False,
    json_file: JsonOutOpt = None,
) -> None:
    """Show every parameter with its value, provenance (paper/assumed) and reason."""
    from dodgelab.config import describe

    cfg = _config(config, sets)
    rows = describe(cfg)
    emit_json({"config_hash": cfg.hash(), "parameters": rows}, json_out, json_file)
    if json_out:
        return
    t = Table(show_edge=False)
    for c in ("parameter", "value", "provenance", "why"):
        t.add_column(c)
    for r in rows:
        t.add_row(r["name"], str(r["value"]), r["provenance"], r["why"])
    out.print(t)
    out.print(f"config hash {cfg.hash()}")


def _register_plugins() -> None:
    from dodgelab.runner_cli import register

    register(app)


_register_plugins()


def _usage_line(exc: typer.TyperException) -> str:
    """typer's usage error as one line: what is wrong, and where the help is."""
    msg = " ".join(exc.format_message().split())
    ctx = getattr(exc, "ctx", None)
    where = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
    return f"{msg}{where}"


def legacy_json_path(argv: list[str]) -> list[str]:
    """``metrics … --json OUT.json`` (the old spelling) → ``--json-out OUT.json``, with a
    deprecation note: ``--json`` is now the flag every command shares."""
    if "metrics" not in argv:
        return argv
    args = list(argv)
    for i, a in enumerate(args):
        value = None
        if a == "--json" and i + 1 < len(args) and args[i + 1].endswith(".json") \
                and not args[i + 1].startswith("-"):
            value, span = args[i + 1], 2
        elif a.startswith("--json="):
            value, span = a.split("=", 1)[1], 1
        if value is not None:
            say(err, "note", "yellow", f"'--json {value}' is deprecated: use '--json-out "
                                       f"{value}' (--json alone prints JSON on stdout)")
            args[i:i + span] = ["--json-out", value]
            break
    return args


#: Commands that call no BLAS/LAPACK (replays are machine-independent: no BLAS on their
#: path): they start OpenBLAS/OpenMP with one thread, as the runner's workers do, unless
#: the environment already says otherwise (~0.04 CPU-s less at numpy's import).
ONE_THREAD_COMMANDS = ("info", "replay", "sweep", "report", "config", "view")
ONE_THREAD_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


#: The console script holds the cyclic garbage collector while the command's stack is
#: imported (``script``); ``resume_gc`` turns it back on.
_gc_held = False


def resume_gc() -> None:
    """Turn the garbage collector back on if the console script held it during start-up,
    moving everything allocated so far (modules, classes, loaded kernels: they live as
    long as the process) out of its reach (``gc.freeze``), so later collections do not
    rescan them (nor finalise them at exit). A no-op otherwise (library callers, tests,
    a second call)."""
    global _gc_held
    if _gc_held:
        import gc

        _gc_held = False
        gc.freeze()
        gc.enable()


def main() -> None:
    """Console-script entry point: run the app, turning user errors into one line."""
    from dodgelab import defer_numba_registries, skip_numba_blas_probe

    skip_numba_blas_probe()
    defer_numba_registries()
    if sys.argv[1:2] not in (["replay"], ["sweep"]):  # those resume it once their stack
        resume_gc()  # is loaded
    if len(sys.argv) > 1 and sys.argv[1] in ONE_THREAD_COMMANDS and "numpy" not in sys.modules:
        for k in ONE_THREAD_ENV:
            os.environ.setdefault(k, "1")
    try:
        rc = app(args=legacy_json_path(sys.argv[1:]), standalone_mode=False)
    except DodgelabError as exc:
        say(err, "error", "red", exc)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        say(err, "error", "red", "interrupted")
        sys.exit(130)
    except OSError as exc:  # an output path the user gave cannot be written
        where = f"{exc.filename}: " if exc.filename else ""
        say(err, "error", "red", f"{where}{exc.strerror or exc}; choose another --out")
        sys.exit(2)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        say(err, "error", "red", "aborted")
        sys.exit(130)
    except typer.TyperException as exc:  # typer's usage errors (bad option, bad value)
        if type(exc).__name__ == "NoArgsIsHelpError":  # bare command: typer printed its
            sys.exit(2)  # help already; no arguments is still a usage error
        say(err, "error", "red", _usage_line(exc))
        sys.exit(2)
    # without standalone mode click returns an Exit's code instead of exiting: typer turns
    # Ctrl-C into Exit(130), and a command may raise typer.Exit(n)
    if isinstance(rc, int) and not isinstance(rc, bool) and rc != 0:
        if rc == 130:
            say(err, "error", "red", "interrupted")
        sys.exit(rc)


#: commands that may end by the fast exit: short ones whose files are all closed by the
#: time ``main`` returns (a replay's result.json, outputs.mcap, trace.npz, replay.rrd).
#: The long ones (synth, report, export, metrics, bench) keep the normal exit: 0.2 s is
#: nothing to them, and a library's writer left to a finaliser stays safe. A local
#: ``sweep`` takes the fast exit only once it has marked its outputs final (below): on
#: two workers its serial part is what limits the speed-up.
FAST_EXIT_COMMANDS = ("replay", "info", "config")

#: set by a long command (``sweep``) as the last step of its success: every file it
#: wrote is complete, closed and renamed into place, and its workers have ended; the
#: fast exit is then safe for it too (``script``).
_outputs_final = False


def outputs_final() -> None:
    """Mark this command's outputs as final (see ``_outputs_final``): the console script
    may then end the process by the fast exit, if the exit code is 0."""
    global _outputs_final
    _outputs_final = True


def _fast_exit_ok(args: list[str]) -> bool:
    """Whether the command line ``args`` may end by :func:`os._exit` (see ``script``)."""
    return not args or args[0] in FAST_EXIT_COMMANDS or args[0].startswith("-") \
        or "--help" in args


def _others_finished(timeout_s: float = 1.0) -> bool:
    """Whether every thread but the main one has ended, waiting up to ``timeout_s`` for
    those already stopping (a progress display's thread is told to stop, not joined)."""
    import time

    end = time.monotonic() + timeout_s
    for t in threading.enumerate():
        if t is not threading.main_thread():
            t.join(max(end - time.monotonic(), 0.0))
    return threading.active_count() == 1


def _unraisable(u: Any) -> None:
    """``sys.unraisablehook`` of the console script: a Ctrl-C that lands inside a callback
    from C (numba's LLVM loading its cached kernels calls back into Python) cannot
    propagate from there, and Python would print it as "Exception ignored ... Traceback"
    and lose it. It is handed back to the main thread instead, from a timer thread 20 ms
    later (:func:`_thread.interrupt_main`; called here it would fire inside this hook), so
    the command stops with its usual one line and exit 130. Anything else goes to the
    default hook."""
    if u.exc_type is not None and issubclass(u.exc_type, KeyboardInterrupt):
        import _thread
        import threading

        t = threading.Timer(0.02, _thread.interrupt_main)
        t.daemon = True
        t.start()
        return
    sys.__unraisablehook__(u)


def script() -> None:
    """The ``dodgelab`` console script: :func:`main`, then the process ends without the
    interpreter's teardown when that is safe.

    Tearing down the replay stack (~600 modules, numba's LLVM modules and execution
    engine) costs ~0.2 CPU-s after the command is done. So once ``main`` has finished
    with an exit code, ``atexit`` handlers run and both output streams are flushed as at
    a normal exit, and the process ends with :func:`os._exit`. Only ``FAST_EXIT_COMMANDS``
    (and ``--help``, ``--version``, usage errors before a command) do so, and a
    ``sweep`` that succeeded once it has called :func:`outputs_final`; anything
    unusual — a thread other than the main one still running after a 1 s wait, a
    non-integer exit status, a stream that cannot be flushed — takes the normal exit
    instead. Library callers and the tests call :func:`main`, which never ends the
    process this way.

    The cyclic garbage collector is held during start-up (:func:`resume_gc`): importing
    the replay stack allocates ~10^6 long-lived objects, and collecting while they pile
    up (~200 collections, one full) cost ~0.06 CPU-s of a smoke replay, for nothing."""
    global _gc_held
    sys.unraisablehook = _unraisable
    if not _gc_held:
        import gc

        if gc.isenabled():
            gc.disable()
            _gc_held = True
    try:
        main()
        code: object = 0
    except SystemExit as exc:
        code = 0 if exc.code is None else exc.code
    if not isinstance(code, int) or isinstance(code, bool) or not 0 <= code <= 255 \
            or not (_fast_exit_ok(sys.argv[1:]) or (_outputs_final and code == 0)) \
            or not _others_finished():
        sys.exit(code)
    import atexit

    atexit._run_exitfuncs()  # logging.shutdown, weakref finalizers, ... as at exit
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (AttributeError, OSError, ValueError):  # no stream, a closed pipe: exit as usual
        sys.exit(code)
    os._exit(code)


if __name__ == "__main__":  # python -m dodgelab.cli: the one dodgelab.cli module's script,
    from dodgelab.cli import script as _script  # so its state (gc, exit) is the commands'

    _script()
