"""A seeded corpus of damaged and degenerate inputs: logs, configs, scenarios, suites.

For every case: no traceback, the README's exit code, no output left behind, the input
unchanged, and for truncations and bit flips the recovered messages equal the count of
bagfactory's independent spec reader. The fast part (a fixed sample of every kind) runs
by default; ``pytest -m fuzz`` runs the whole corpus. Each group prints its case and
outcome counts (``-s`` shows them).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import struct
import sys
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import bagfactory as bf
import numpy as np
import pytest
from cliout import message_lines

from dodgelab.log.writer import McapBagWriter

pytestmark = pytest.mark.fuzz  # `pytest -m fuzz` selects this file and runs it whole

SEED = 20261217
SMOKE0 = Path(__file__).resolve().parents[1] / "sample_logs" / "smoke" / "smoke-0000.mcap"

# the README's exit codes for what a case is
EXIT = {"ok": 0, "not_found": 3, "not_a_recording": 4, "damaged": 5, "missing_role": 6,
        "bad_data": 7, "bad_config": 8}


def _full(request) -> bool:
    return "fuzz" in (request.config.getoption("-m") or "")


@dataclass
class Run:
    code: int
    out: str
    err: str


def run_cli(*args: object) -> Run:
    """``dodgelab ARGS`` in this process (as the console script runs it): exit code,
    stdout, stderr. Anything but a clean exit — a traceback — fails the test."""
    from dodgelab import cli

    o, e = io.StringIO(), io.StringIO()
    old = sys.argv
    sys.argv = ["dodgelab", *map(str, args)]
    code = 0
    try:
        with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):
            cli.main()
    except SystemExit as exc:
        code = int(exc.code or 0)
    except Exception:  # noqa: BLE001 - a traceback: reported as the case's failure
        import traceback

        return Run(-1, o.getvalue(), "Traceback: " + traceback.format_exc()[-600:])
    finally:
        sys.argv = old
    return Run(code, o.getvalue(), e.getvalue())


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


class Tally:
    """Outcome counts of one group; failures collected so all are reported at once."""

    def __init__(self, name: str) -> None:
        self.name, self.outcomes, self.failures = name, Counter(), []

    def check(self, case: str, ok: bool, outcome: str, why: str = "") -> None:
        self.outcomes[outcome] += 1
        if not ok:
            self.failures.append(f"{case}: {why}")

    def finish(self) -> None:
        n = sum(self.outcomes.values())
        print(f"\nfuzz {self.name}: {n} cases, outcomes "
              + ", ".join(f"{k}={v}" for k, v in sorted(self.outcomes.items())))
        assert not self.failures, f"{len(self.failures)} of {n} cases failed:\n" + \
            "\n".join(self.failures[:20])


# -- logs: truncations and single-bit flips --------------------------------------------

@pytest.fixture(scope="module")
def small(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("fuzz") / "small.mcap"
    with McapBagWriter(p, chunk_size=20_000) as w:
        w.metadata("dodgelab.test", {"rig": "bench"})
        for topic, ty, t, msg in bf.messages(n_frames=30):
            w.write(topic, ty, msg, t)
    return p


# header fields of each record kind: (name, offset in the record, size); the opcode and
# length come first in every record
_FIELDS = {
    0x06: [("start", 9, 8), ("end", 17, 8), ("usize", 25, 8), ("crc", 33, 4),
           ("clen", 37, 4), ("compression", 41, 4), ("records_len", 45, 8)],
    0x07: [("channel", 9, 2), ("entries_len", 11, 4)],
    0x0C: [("name_len", 9, 4)],
    0x01: [("profile_len", 9, 4)],
    0x0F: [("crc", 9, 4)],
}


def mcap_cases(orig: bytes, rng: np.random.Generator, full: bool
               ) -> Iterator[tuple[str, bytes]]:
    """``(case name, damaged bytes)``: truncations at record boundaries and inside
    records, and one-bit flips in every record's opcode, length and header fields, and
    in the footer (sampled unless ``full``)."""
    recs = bf.spec_records(orig)
    f = len(orig) - 8 - 29
    cuts: list[tuple[str, int]] = [(f"cut@rec{i}", p) for i, (p, _o, _e) in enumerate(recs)]
    cuts += [(f"cut-in-rec{i}", int(rng.integers(p + 1, e))) for i, (p, _o, e) in
             enumerate(recs) if e - p > 1]
    cuts += [("cut@footer", f), ("cut-in-magic", len(orig) - 3), ("cut@8", 8), ("cut@5", 5)]
    flips: list[tuple[str, int]] = []
    for i, (p, op, e) in enumerate(recs):
        flips.append((f"flip-op-rec{i}({op:#x})", p))
        flips.append((f"flip-len-rec{i}", p + 1 + int(rng.integers(0, 8))))
        for name, off, size in _FIELDS.get(op, []):
            if p + off + size <= e:
                flips.append((f"flip-{name}-rec{i}", p + off + int(rng.integers(0, size))))
    for name, off, size in [("op", 0, 1), ("len", 1, 8), ("summary_start", 9, 8),
                            ("summary_offset_start", 17, 8), ("summary_crc", 25, 4)]:
        flips.append((f"flip-footer-{name}", f + off + int(rng.integers(0, size))))
    if not full:
        pick = lambda xs, n: [xs[int(i)] for i in sorted(rng.choice(len(xs), n, False))]  # noqa: E731
        cuts = pick(cuts, min(45, len(cuts)))
        flips = pick(flips, min(125, len(flips)))
    for name, at in cuts:
        yield name, orig[:at]
    for name, at in flips:
        d = bytearray(orig)
        d[at] ^= 1 << int(rng.integers(0, 8))
        yield name, bytes(d)


def _check_log_case(t: Tally, case: str, orig: bytes, damaged: bytes, path: Path,
                    strict: bool = True) -> None:
    path.write_bytes(damaged)
    before = _sha(path)
    expect = bf.spec_expected(orig, damaged) if len(damaged) > 8 else []
    r = run_cli("info", path, "--json")
    unchanged = _sha(path) == before
    if len(damaged) < 8 or damaged[:8] != bf.SPEC_MAGIC:
        want = EXIT["not_a_recording"]
    elif not expect:
        want = EXIT["damaged"]
    else:
        want = EXIT["ok"]
    got_n = json.loads(r.out)["messages"] if r.code == 0 and r.out else 0
    outcome = {0: "recovered", 4: "not_a_recording", 5: "nothing_recoverable"}.get(
        r.code, f"exit{r.code}")
    if r.code == 0 and damaged != orig and "warning" not in r.err:
        outcome = "undetected"
    ok = r.code == want and got_n == len(expect) and unchanged
    # a flip that changes nothing a reader uses may go unnoticed, but an opcode or
    # length flip, and any cut, must be reported
    if outcome == "undetected" and ("-op-" in case or "-len-" in case or "cut" in case):
        ok = False
    t.check(case, ok, outcome, f"exit {r.code} (want {want}), {got_n} messages (spec "
            f"{len(expect)}), unchanged={unchanged}, stderr={r.err.strip()[:160]}")
    if strict and r.code == 0 and damaged != orig and outcome != "undetected":
        s = run_cli("info", path, "--strict")
        t.check(case + " --strict", s.code == EXIT["damaged"], "strict_exit5",
                f"--strict exit {s.code}")


def test_fuzz_small_log(small, tmp_path, request):
    full = _full(request)
    rng = np.random.default_rng(SEED)
    orig = small.read_bytes()
    t = Tally("log (truncations, bit flips)" + (" full" if full else ""))
    for k, (case, damaged) in enumerate(mcap_cases(orig, rng, full)):
        _check_log_case(t, case, orig, damaged, tmp_path / "case.mcap",
                        strict=full or k % 4 == 0)
    assert small.read_bytes() == orig
    t.finish()


@pytest.mark.skipif(not SMOKE0.is_file(), reason="sample logs missing")
def test_fuzz_smoke_log(tmp_path, request):
    if not _full(request):
        pytest.skip("the full corpus runs with -m fuzz")
    rng = np.random.default_rng(SEED + 1)
    orig = SMOKE0.read_bytes()
    t = Tally("smoke-0000 (truncations, bit flips)")
    for case, damaged in mcap_cases(orig, rng, True):
        _check_log_case(t, case, orig, damaged, tmp_path / "case.mcap")
    t.finish()


def test_fuzz_special_inputs(tmp_path):
    """Not recordings at all: missing, empty, a folder of nothing, text, random bytes."""
    t = Tally("special inputs")
    rng = np.random.default_rng(SEED + 2)
    cases = {"missing": (tmp_path / "nope.mcap", EXIT["not_found"])}
    (tmp_path / "empty.mcap").write_bytes(b"")
    cases["empty"] = (tmp_path / "empty.mcap", EXIT["not_a_recording"])
    (tmp_path / "text.mcap").write_text("hello\n")
    cases["text"] = (tmp_path / "text.mcap", EXIT["not_a_recording"])
    (tmp_path / "rand.bag").write_bytes(rng.integers(0, 256, 5000, dtype=np.uint8).tobytes())
    cases["random"] = (tmp_path / "rand.bag", EXIT["not_a_recording"])
    (tmp_path / "magic.mcap").write_bytes(bf.SPEC_MAGIC)
    cases["magic only"] = (tmp_path / "magic.mcap", EXIT["damaged"])
    (tmp_path / "ros1.bag").write_bytes(b"#ROSBAG V2.0\n" + bytes(64))
    cases["ros1 header only"] = (tmp_path / "ros1.bag", EXIT["not_a_recording"])
    (tmp_path / "emptydir").mkdir()
    cases["empty folder"] = (tmp_path / "emptydir", EXIT["not_a_recording"])
    for name, (p, want) in cases.items():
        r = run_cli("info", p)
        one_line = len(message_lines(r.err)) == 1
        t.check(name, r.code == want and one_line, f"exit{r.code}",
                f"exit {r.code} (want {want}): {r.err.strip()[:160]}")
    t.finish()


# -- degenerate content -------------------------------------------------------------------

def content_cases(rng: np.random.Generator) -> Iterator[tuple[str, object, int]]:
    """``(name, edit(topic, msg, t, factory) -> msg | None, exit code of info --check)``;
    replay's is the same except for a missing role (info lists it, replay needs it)."""
    from dodgelab.types import CameraModel

    def info_k(value):
        def edit(topic, msg, t, F):
            if topic.endswith("color/camera_info"):
                K = np.full((3, 3), value) if np.isscalar(value) else value
                return F.camera_info(t, CameraModel(bf.W, bf.H, K))
            return msg
        return edit

    yield "K zero", info_k(0.0), EXIT["bad_data"]
    yield "K nan", info_k(np.nan), EXIT["bad_data"]
    yield "K inf", info_k(np.inf), EXIT["bad_data"]
    for pos in (np.array([np.nan, 0, 0]), np.array([0, np.inf, 0])):
        def tf(topic, msg, t, F, pos=pos):
            if topic == "/tf_static":
                return F.tf_message([F.transform_stamped(
                    t, "uav", "camera_color_optical_frame", pos, bf.q_uav_cam())])
            return msg
        yield f"mount {pos.tolist()}", tf, EXIT["bad_data"]

    def tf_zero_q(topic, msg, t, F):
        if topic == "/tf_static":
            return F.tf_message([F.transform_stamped(
                t, "uav", "camera_color_optical_frame", bf.P_UAV_CAM, np.zeros(4))])
        return msg
    yield "mount zero quaternion", tf_zero_q, EXIT["bad_data"]
    for bad in (np.nan, np.inf, -np.inf):
        def poses(topic, msg, t, F, bad=bad):
            if topic == "/vrpn_mocap/uav/pose":
                return F.pose_stamped(t, "world", np.array([bad, 0, 1.5]),
                                      np.array([0, 0, 0, 1.0]))
            return msg
        yield f"all uav poses {bad}", poses, EXIT["bad_data"]
    frac = float(rng.uniform(0.05, 0.3))

    def some_nan(topic, msg, t, F):
        if topic == "/vrpn_mocap/uav/pose" and (t // 8_333_333) % int(1 / frac) == 0:
            return F.pose_stamped(t, "world", np.full(3, np.nan), np.array([0, 0, 0, 1.0]))
        return msg
    yield f"{frac:.0%} uav poses nan (a gap)", some_nan, EXIT["ok"]
    for topic_end in ("aligned_depth_to_color/image_raw", "color/image_raw",
                      "detector/keypoints", "color/camera_info", "/vrpn_mocap/uav/pose"):
        def drop(topic, msg, t, F, e=topic_end):
            return None if topic.endswith(e) else msg
        yield f"no {topic_end}", drop, EXIT["missing_role"] if topic_end != "color/image_raw" \
            else EXIT["ok"]
    k = int(rng.integers(1, 9))

    def short(topic, msg, t, F):
        if topic.endswith("aligned_depth_to_color/image_raw") and (t - bf.T0) // 33_333_333 == k:
            msg.data = msg.data[: len(msg.data) // 3]
        return msg
    yield f"depth frame {k} short", short, EXIT["bad_data"]

    def misaligned(topic, msg, t, F):
        if topic.endswith("aligned_depth_to_color/image_raw"):
            return F.image(t, "camera_color_optical_frame",
                           np.full((bf.H // 2, bf.W // 2), 2000, np.uint16), "16UC1")
        return msg
    yield "depth half size", misaligned, EXIT["bad_data"]

    def bad_enc(topic, msg, t, F):
        if topic.endswith("color/image_raw"):
            msg.encoding = "yuv422_weird"
        return msg
    yield "unknown colour encoding", bad_enc, EXIT["bad_data"]


def test_fuzz_degenerate_content(tmp_path):
    from dodgelab.log.msgs import MsgFactory

    F = MsgFactory()
    t = Tally("degenerate content")
    rng = np.random.default_rng(SEED + 3)
    for name, edit, want in content_cases(rng):
        p = tmp_path / "c.mcap"
        with McapBagWriter(p) as w:
            for topic, ty, tt, msg in bf.messages():
                m = edit(topic, msg, tt, F)
                if m is not None:
                    w.write(topic, ty, m, tt)
        before = _sha(p)
        out = tmp_path / "out"
        r = run_cli("info", p, "--check")
        want_info = EXIT["ok"] if want == EXIT["missing_role"] else want
        ok = r.code == want_info and _sha(p) == before
        if want == EXIT["bad_data"]:
            ok = ok and "first bad message" in r.err
        t.check(name, ok, f"exit{r.code}", f"exit {r.code} (want {want_info}): {r.err[:200]}")
        if want in (EXIT["bad_data"], EXIT["missing_role"]):
            rr = run_cli("replay", p, "--out", out, "--no-rerun")
            t.check(name + " replay", rr.code == want and not out.exists(), f"replay{rr.code}",
                    f"replay exit {rr.code} (want {want}), out left={out.exists()}: "
                    f"{rr.err[:200]}")
    t.finish()


# -- configs --------------------------------------------------------------------------------

def config_cases(rng: np.random.Generator, full: bool) -> Iterator[tuple[str, str]]:
    """``(name, TOML text)`` that must be rejected (exit 8): every numeric parameter set
    to NaN, inf, a string, a boolean, a list; a positive one set negative; unknown keys
    and sections; absurd values (a mocap at 10 MHz, zero lag); broken TOML."""
    from dodgelab.config import describe

    rows = [r for r in describe() if isinstance(r["value"], (int, float))
            and not isinstance(r["value"], bool)]
    if not full:
        rows = [rows[int(i)] for i in sorted(rng.choice(len(rows), 25, replace=False))]
    for r in rows:
        sec, key = r["name"].split(".", 1)
        for bad in ("nan", "inf", "-inf", '"12"', "true", "[1, 2]"):
            yield f"{r['name']}={bad}", f"[{sec}]\n{key} = {bad}\n"
        if r["value"] > 0:
            yield f"{r['name']}<0", f"[{sec}]\n{key} = {-abs(r['value']) - 1}\n"
    yield "unknown section", "[warp]\nspeed = 9\n"
    yield "unknown key", "[log]\nspeed = 9\n"
    yield "not a table", "log = 3\n"
    yield "broken toml", "[log\npair_tolerance_ms = \n"
    for text in ("[synth]\nmocap_rate_hz = 1e7\n", "[sim]\nuav_lag_s = 0\n",
                 "[perception]\ndepth_window_px = 100000\n", "[sim]\nlatency = \"warp\"\n",
                 "[log.camera_mount]\ntranslation = [0, 0]\n",
                 "[log.camera_mount]\ntranslation = [0, 0, 0]\nquaternion = [0, 0, 0, 0]\n",
                 "[log]\ntopics = 5\n"):
        yield "absurd " + text.strip().replace("\n", " "), text


def test_fuzz_configs(tmp_path, request):
    from dodgelab.config import load_config
    from dodgelab.errors import ConfigError

    full = _full(request)
    t = Tally("configs" + (" full" if full else ""))
    rng = np.random.default_rng(SEED + 4)
    for name, text in config_cases(rng, full):
        p = tmp_path / "c.toml"
        p.write_text(text)
        try:
            load_config(p)
            t.check(name, False, "accepted", "accepted")
        except ConfigError as exc:
            t.check(name, "\n" not in str(exc), "exit8")
    log = bf.write_mcap(tmp_path / "a.mcap")
    for text in ("[sim]\nuav_lag_s = 0\n", "[log]\npose_max_gap_ms = nan\n"):
        p = tmp_path / "c.toml"
        p.write_text(text)
        out = tmp_path / "out"
        r = run_cli("replay", log, "--config", p, "--out", out, "--no-rerun")
        t.check("cli " + text.strip(), r.code == 8 and not out.exists(), f"cli-exit{r.code}",
                f"exit {r.code}: {r.err[:160]}")
    t.finish()


# -- scenarios and suites -----------------------------------------------------------------

_GOOD = {"trial_id": "s1", "kind": "hover", "distance_m": 3.0, "speed_band": "med",
         "duration_s": 2.5}


def scenario_cases(rng: np.random.Generator) -> Iterator[tuple[str, dict]]:
    for tid in ("../x", "/abs/x", "..", ".", "a/b", "-rf", "", "a\\b", "x\ny"):
        yield f"trial_id {tid!r}", {**_GOOD, "trial_id": tid}
    for key in ("distance_m", "angle_deg", "duration_s", "uav_altitude_m", "uav_speed_mps",
                "gust_mps"):
        for bad in (math.nan, math.inf, "far", True, -1e9, 1e9):
            if key == "angle_deg" and bad in (True,):
                continue
            yield f"{key}={bad!r}", {**_GOOD, key: bad}
    for key, bad in (("transport", "smoke-signals"), ("kind", "juggle"), ("hand", "third"),
                     ("speed_band", "ludicrous"), ("attackers", 3), ("jpeg_quality", 5),
                     ("wind_mps", [1, 2]), ("wind_mps", [math.nan, 0, 0]),
                     ("obstacles", [[1, 2, 3]]), ("speed_mps", -4.0), ("bogus_key", 1)):
        yield f"{key}={bad!r}", {**_GOOD, key: bad}
    for _ in range(10):  # random junk in a random numeric field
        key = ["distance_m", "angle_deg", "duration_s", "gust_mps"][int(rng.integers(4))]
        yield f"junk {key}", {**_GOOD, key: str(rng.integers(0, 10**6))}


def test_fuzz_scenarios(tmp_path):
    from dodgelab.errors import ConfigError
    from dodgelab.synth.scenario import Scenario

    t = Tally("scenarios")
    rng = np.random.default_rng(SEED + 5)
    for name, data in scenario_cases(rng):
        try:
            Scenario.from_dict(data, where="fuzz")
            t.check(name, False, "accepted", "accepted")
        except ConfigError as exc:
            t.check(name, "\n" not in str(exc), "exit8", str(exc))
    # through the CLI: nothing written, nothing outside --out
    for tid in ("../escape", "/tmp/../escape"):
        p = tmp_path / "s.toml"
        p.write_text(f'trial_id = "{tid}"\nkind = "hover"\ndistance_m = 3.0\n'
                     'speed_band = "med"\nduration_s = 2.5\n')
        out = tmp_path / "o" / "out"
        r = run_cli("synth", "--scenario", p, "--out", out)
        t.check(f"cli {tid}", r.code == 8 and not (tmp_path / "o").exists()
                and not (tmp_path / "escape.mcap").exists(), f"cli-exit{r.code}", r.err[:160])
    t.finish()


def test_fuzz_suites(tmp_path):
    """Suite definitions (synth) and suite indexes (replay) that must be rejected."""
    t = Tally("suites")
    base = {"name": "fz", "defaults": {"kind": "hover", "duration_s": 2.5},
            "groups": [{"name": "g", "set": {"distance_m": 3.0, "speed_band": "med"}}]}
    bad_suites = {
        "not json": "{",
        "no groups": json.dumps({"name": "fz"}),
        "group traversal": json.dumps({**base, "groups": [{"name": "../../x", "set": {
            "distance_m": 3.0, "speed_band": "med"}}]}),
        "name traversal": json.dumps({**base, "name": "../x"}),
        "bad synth_config": json.dumps({**base, "synth_config": {"mocap_rate_hz": 1e9}}),
        "synth_config type": json.dumps({**base, "synth_config": {"width": "wide"}}),
        "bad factor": json.dumps({**base, "groups": [{"name": "g", "set": {
            "distance_m": "far", "speed_band": "med"}}]}),
        "bad transport": json.dumps({**base, "defaults": {**base["defaults"],
                                                         "transport": "pigeon"}}),
        "repeat negative": json.dumps({**base, "groups": [{**base["groups"][0],
                                                            "repeat": -1}]}),
    }
    for k, (name, text) in enumerate(bad_suites.items()):
        p = tmp_path / "suite.json"
        p.write_text(text)
        out = tmp_path / f"o{k}" / "out"
        r = run_cli("synth", "--suite", p, "--out", out)
        outside = sorted(str(x) for x in tmp_path.rglob("*.mcap")  # outside every --out
                         if not x.relative_to(tmp_path).parts[0].startswith("o"))
        if name == "group traversal":  # group names never reach file names: fine, inside
            ok = r.code in (0, 8) and not outside and (r.code == 0) == out.exists()
        else:
            ok = r.code == 8 and not (tmp_path / f"o{k}").exists() and not outside
        t.check(name, ok, f"exit{r.code}",
                f"exit {r.code}, out left={out.exists()}, outside={outside}: "
                f"{r.err.strip()[:200]}")
    log = bf.write_mcap(tmp_path / "a.mcap")
    for tid in ("../evil", "/abs/evil", "..", "a/b"):
        d = tmp_path / "idx"
        d.mkdir(exist_ok=True)
        (d / "a.mcap").write_bytes(log.read_bytes())
        (d / "suite.json").write_text(json.dumps(
            {"suite": "x", "trials": [{"trial_id": tid, "file": "a.mcap"}]}))
        out = tmp_path / "r" / "out"
        r = run_cli("replay", d, "--out", out, "--no-rerun")
        t.check(f"index {tid!r}", r.code == 8 and not (tmp_path / "r").exists()
                and not (tmp_path / "evil").exists(), f"index-exit{r.code}", r.err[:160])
    t.finish()


def test_spec_reader_agrees_with_the_scanner_on_intact_logs(small):
    """The oracle itself: on an intact file both count every message the same way."""
    from dodgelab.log.mcapio import ScanState, scan_mcap

    orig = small.read_bytes()
    got = sorted((c.id, m.log_time, bytes(m.data)) for c, m in scan_mcap(small, ScanState()))
    assert got == bf.spec_expected(orig, orig) and len(got) > 400
    (n,) = struct.unpack_from("<Q", orig, 9)
    assert n > 0
