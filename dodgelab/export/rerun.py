"""``replay.rrd``: a Rerun recording of one replay, with a default blueprint.

Entities (timelines ``ros_time`` = ``t0_ns + t`` and ``trial_time`` = ``t``):

- ``/world`` — Z up. ``/world/uav/sim``, ``/world/uav/recorded``, ``/world/projectile``:
  the current position (Points3D over time) and ``…_path`` the whole path (static).
  ``/world/goal`` (static).
- ``/world/people/{id}/joints`` (Points3D of class 0, keypoint ids = COCO-17 joints, labels
  off): the static AnnotationContext at ``/world/people`` names the joints (on hover) and
  draws the skeleton's edges; at the image stamp ``t_s``.
- ``/world/candidates/surviving`` (LineStrips3D, bold), ``…/envelopes`` (Ellipsoids3D,
  spheres of R(θ) + R_s every 0.1 s along each surviving trajectory) and ``…/pruned``
  (thin, faded): every candidate from the moment it became visible (``t_visible_s``)
  until :data:`FADE_S` after it expires (``t_release + survival``); see
  :func:`_log_candidates` for which is which. ``/world/nearest_threat/tube`` and
  ``…/trajectory``: at each of those rows, the surviving candidate nearest to the UAV
  (the one that sets the risk margin) with its ivory tube; the default 3D view shows
  this tube and leaves every candidate's envelopes to the "Ivory tubes (all)" tab.
- ``/world/closest_approach`` (static segment UAV–projectile at the closest approach).
- ``/world/plan`` (LineStrips3D), each accepted plan from ``t_active_s``.
- ``/world/camera`` (Transform3D from ``T_world_cam`` when frames carry poses),
  ``/world/camera/image`` (Pinhole), ``…/image/rgb`` (EncodedImage: the log's own
  JPEG/PNG bytes, passed through; raw colour is encoded as JPEG),
  ``…/image/keypoints/{i}`` (Points2D of class 0, the same annotation context at
  ``…/image/keypoints``): the pipeline's 2D keypoints at their image stamp;
  ``/world/camera/depth`` (Pinhole) and ``…/depth/image`` every :data:`DEPTH_EVERY`-th
  frame: the recording's own 16-bit mm PNGs (``compressedDepth``) as EncodedDepthImage
  at full resolution, passed through, else DepthImage (uint16 mm) at 1/:data:`DEPTH_STRIDE`
  resolution (:func:`_view_frames`).
- ``/metrics/distance`` (UAV–projectile, m, where the projectile is known),
  ``/metrics/surviving`` (surviving candidates at every perception output's
  ``t_visible_s``, from the first frame), ``/metrics/risk_margin`` (:func:`risk_margin`
  at the same times, where a candidate survives), ``/metrics/solve_ms`` (per planner
  call at ``t_s``).
- ``/events`` (TextLog, one per non-null event).
- Baseline (``--system lu2022``) only: ``/world/baseline/tracks`` (Points3D, the confirmed
  3D-SORT tracks' filter positions, labelled by track id),
  ``/world/baseline/predictions`` (LineStrips3D, each track's predicted trajectory) and
  ``/world/camera/image/baseline_boxes`` (Boxes2D, the detection that updated each
  track), at every perception output's ``t_visible_s`` (empty rows clear them).

Sensor-derived data is logged at its stamp; decisions at the time they took effect.
Bulk series go through ``send_columns``. The chunks are built directly from those
columns by a :class:`ChunkLog` (no scratch recording; the SDK's own logging path,
:func:`raw_chunks`, stays as the tests' reference) and written by one
:class:`rerun.RecordingStream`. The recording is named ``trial / system / planner``
(:func:`recording_name`), its start time is the trial's t0 and the default timeline is
``trial_time``. The bulk columns are built with pyarrow (:func:`_column`; each checked in
the tests against the archetype classes' own), the static style rows converted once per
process (:func:`_style`) and each one's chunk too (:func:`_style_chunk`: the same in every
recording, so its ids come from its content, :func:`style_number` from
:data:`STYLE_BASE`, not from the trial), and the default blueprint's chunks built once per
process with only the 3D eye's rows per recording (:func:`blueprint_chunks`). With a
``recording_id`` the file is reproducible byte for byte: every
message of the stream is (:func:`write_rrd`), and the footer, which the SDK lays out in
hash-map order, is rewritten in a canonical order (:func:`canonical_footer`). The
recording is written under a ``.part`` name and renamed once flushed.
"""

from __future__ import annotations

import functools
import hashlib
import mmap
import os
import re
import struct
import time
import uuid
from collections.abc import Iterable, Sequence
from datetime import timedelta
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
from numba import njit
from rerun.chunk import Chunk as _Chunk
from rerun_bindings import ChunkInternal as _ChunkInternal

from dodgelab.export.outputs_mcap import SPHERE_STEP_S, gravity_of
from dodgelab.export.view import (  # noqa: F401 - DEPTH_* are this module's too
    DEPTH_EVERY,
    DEPTH_STRIDE,
    JPEG_QUALITY,
    ViewFrame,
    view_frame,
)
from dodgelab.sim.trace import ReplayTrace
from dodgelab.threat.ballistic import predict
from dodgelab.threat.ivory import ThreatSet, finite_candidates, radius
from dodgelab.types import COCO17, COCO17_EDGES, RgbdFrame

APPLICATION_ID = "dodgelab"
#: Candidate trajectories are drawn with a point every 50 ms (a parabola needs few), and
#: their expiries are shown on a 1/30 s grid.
RRD_TRAJ_STEP_S = 0.05
CANDIDATE_DT_S = 1.0 / 30.0
#: Candidates stay on screen, faded, this long after they expire (s).
FADE_S = 0.3
IMAGE = "/world/camera/image"
CAND = "/world/candidates"
NEAREST = "/world/nearest_threat"
DEPTH = "/world/camera/depth"

_C_SIM = (0, 170, 255)
_C_REC = (150, 150, 150)
_C_PRO = (255, 40, 40)
_C_PLAN = (40, 220, 60)
_C_SKEL = (255, 220, 0)
_C_CAND = (255, 120, 0)
_C_ENV = (255, 150, 30, 60)
_C_NEAR = (255, 60, 160, 90)  # the ivory tube nearest to the UAV
_C_FADED = (255, 200, 150, 70)
_C_CLOSEST = (255, 0, 255)
_C_BALL = (210, 255, 40)  # the baseline's tennis-ball tracks


def _fix_ids(node: Any, key: str) -> None:
    """Give the blueprint's containers and views ids derived from their place in the
    layout (the SDK draws random UUIDs, which would make every file differ)."""
    if hasattr(node, "id"):
        node.id = uuid.uuid5(uuid.NAMESPACE_URL, "dodgelab-blueprint/" + key)
    for i, child in enumerate(getattr(node, "contents", None) or []):
        if not isinstance(child, str):
            _fix_ids(child, f"{key}/{i}")


#: The default 3D view: everything under /world except the depth (its cloud has its own
#: hidden view) and the colour image (its frustum and 2D skeleton stay).
WORLD_CONTENTS = ["+ /world/**", "- /world/camera/depth/**", "- /world/camera/image/rgb",
                  "- /world/candidates/envelopes"]


def side_eye(trace: ReplayTrace) -> rrb.EyeControls3D | None:
    """A 3D eye looking from the side at the thrower and the UAV: at the midpoint of the
    thrower's first seen joints (else the projectile's first position) and the UAV's
    start, from 2× their distance (at least 5 m) along the horizontal perpendicular, 1 m
    above; None without both."""
    joints = []  # the first person's valid, finite joints seen (the first non-empty set)
    for p in trace.perception:
        for _, J, v in p.joints:
            j = np.asarray(J, float).reshape(-1, 3)[np.asarray(v, bool).reshape(-1)]
            j = j[np.all(np.isfinite(j), axis=1)]
            if len(j):
                joints = [j]
                break
        if joints:
            break
    sim = np.asarray(trace.sim_p, float).reshape(-1, 3)
    sim = sim[np.all(np.isfinite(sim), axis=1)]
    ball = np.asarray(trace.projectile_p, float).reshape(-1, 3)
    ball = ball[np.all(np.isfinite(ball), axis=1)]
    if not (joints or len(ball)) or not len(sim):
        return None
    # the thrower, or where the projectile is first seen (a baseline trace has no joints)
    thrower, uav = (joints[0].mean(axis=0) if joints else ball[0]), sim[0]
    mid = 0.5 * (thrower + uav)
    axis = (uav - thrower) * np.array([1.0, 1.0, 0.0])
    n = float(np.linalg.norm(axis))
    perp = np.array([-axis[1], axis[0], 0.0]) / n if n > 1e-6 else np.array([0.0, -1.0, 0.0])
    pos = mid + perp * max(5.0, 2.0 * n) + np.array([0.0, 0.0, 1.0])
    return rrb.EyeControls3D(position=pos.tolist(), look_target=mid.tolist(),
                             eye_up=[0.0, 0.0, 1.0])


def default_blueprint(roots: Sequence[str] = ("",), timeline: str = "trial_time",
                      eye: rrb.EyeControls3D | None = None) -> rrb.Blueprint:
    """The layout that explains a dodge (one arm, or several under their entity roots).

    Left (3/5 wide): the 3D world (thrower skeleton, candidate trajectories — surviving
    ones bold, pruned/pending ones faded —, the ivory tube nearest to the UAV, accepted
    plan, flown and recorded UAV, the real projectile, the closest approach) and, in
    hidden tabs beside it, every surviving candidate's ivory tube (hundreds of spheres
    that would hide the scene) and the depth point cloud. Right: camera image with the
    2D skeleton, the depth image, and the time series (UAV–projectile distance, risk
    margin, surviving candidates, solve time) over one plot each, every arm in the same
    plot (in its UAV's colour); the events text log at the bottom. Time panel on
    ``timeline`` (trial time by default); ``eye`` (e.g. :func:`side_eye`) places the 3D
    views' camera, else the viewer frames the scene.
    """
    multi = len(roots) > 1
    world = rrb.Spatial3DView(
        origin="/" if multi else f"{roots[0]}/world", name="World (3D)",
        contents=[c.replace("/world", f"{r}/world") for r in roots for c in WORLD_CONTENTS],
        eye_controls=eye)
    cloud = rrb.Spatial3DView(origin=f"{roots[0]}/world", name="Depth cloud",
                              contents=[f"+ {roots[0]}/world/camera/depth/**",
                                        f"+ {roots[0]}/world/people/**"])
    tubes = rrb.Spatial3DView(origin=f"{roots[0]}/world", name="Ivory tubes (all)",
                              contents=[f"+ {roots[0]}/world/candidates/**",
                                        f"+ {roots[0]}/world/people/**",
                                        f"+ {roots[0]}/world/uav/**",
                                        f"+ {roots[0]}/world/projectile/**"],
                              eye_controls=eye)
    cam = [rrb.Spatial2DView(origin=f"{r}{IMAGE}", name="Camera") for r in roots[:1]]
    depth = [rrb.Spatial2DView(origin=f"{r}{DEPTH}", name="Depth") for r in roots[:1]]

    def series(leaf: str, title: str) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(origin="/", name=title,
                                  contents=[f"+ {r}/metrics/{leaf}" for r in roots])

    plots = [series("distance", "UAV–projectile distance (m)"),
             series("risk_margin", "Risk margin (m)"),
             rrb.Horizontal(series("surviving", "Surviving candidates"),
                            series("solve_ms", "Solve time (ms)"))]
    events = rrb.TextLogView(origin="/", name="Events",
                             contents=[f"+ {r}/events" for r in roots])
    right = rrb.Vertical(*([] if multi else cam + depth), *plots, events,
                         row_shares=None if multi else [3, 2, 2, 2, 2, 2])
    bp = rrb.Blueprint(
        rrb.Horizontal(rrb.Tabs(world, tubes, cloud, active_tab=0), right, column_shares=[3, 2]),
        rrb.TimePanel(timeline=timeline),
        collapse_panels=True,
    )
    _fix_ids(bp.root_container, "root")
    return bp


def recording_name(trace: ReplayTrace) -> str:
    """``trial / system / planner``: the name the viewer shows for the recording."""
    return f"{trace.trial} / {trace.system} / {trace.planner}"


class _Clock:
    """Both timelines for rec.log (stateful) and send_columns (columnar)."""

    def __init__(self, rec: rr.RecordingStream, t0_ns: int) -> None:
        self.rec, self.t0 = rec, int(t0_ns)

    def ns(self, t_s: float) -> int:
        return self.t0 + round(float(t_s) * 1e9)

    def set(self, t_s: float) -> None:
        rel = round(float(t_s) * 1e9)
        self.rec.set_time("ros_time", timestamp=np.datetime64(self.t0 + rel, "ns"))
        self.rec.set_time("trial_time", duration=np.timedelta64(rel, "ns"))

    def set_ns(self, stamp_ns: int) -> None:
        rel = int(stamp_ns) - self.t0
        self.rec.set_time("ros_time", timestamp=np.datetime64(int(stamp_ns), "ns"))
        self.rec.set_time("trial_time", duration=np.timedelta64(rel, "ns"))

    def columns_ns(self, stamps_ns: Sequence[int]) -> list[_TimeCol]:
        ns = np.asarray(stamps_ns, np.int64)
        return [_TimeCol("ros_time", _time_array(ns, pa.timestamp("ns"))),
                _TimeCol("trial_time", _time_array(ns - self.t0, pa.duration("ns")))]

    def columns(self, t_s: np.ndarray) -> list[_TimeCol]:
        rel = np.round(np.asarray(t_s, float) * 1e9).astype(np.int64)
        return [_TimeCol("ros_time", _time_array(rel + self.t0, pa.timestamp("ns"))),
                _TimeCol("trial_time", _time_array(rel, pa.duration("ns")))]


class _TimeCol:
    """A time column for ``send_columns`` (what :class:`rerun.TimeColumn` hands over: a
    timeline name and its Arrow array), built straight from int64 nanoseconds."""

    __slots__ = ("name", "array")

    def __init__(self, name: str, array: pa.Array) -> None:
        self.name, self.array = name, array

    def timeline_name(self) -> str:
        return self.name

    def as_arrow_array(self) -> pa.Array:
        return self.array


class _Col:
    """A component column for ``send_columns`` (what :class:`rerun.ComponentColumn` hands
    over: a descriptor and a list array, one list per row), built with pyarrow directly;
    :func:`_column` makes one."""

    __slots__ = ("descriptor", "array")

    def __init__(self, descriptor: Any, array: pa.Array) -> None:
        self.descriptor, self.array = descriptor, array

    def component_descriptor(self) -> Any:
        return self.descriptor

    def as_arrow_array(self) -> pa.Array:
        return self.array


def _column(descriptor: Any, values: pa.Array, lengths: Any = None) -> _Col:
    """``values`` cut into rows of ``lengths`` (one per row by default), as
    ``Archetype.columns(...).partition(lengths)`` does."""
    if lengths is None:
        off = np.arange(len(values) + 1, dtype=np.int32)
    else:
        off = np.concatenate([[0], np.cumsum(np.asarray(lengths, np.int64))]).astype(np.int32)
    return _Col(descriptor, pa.ListArray.from_arrays(pa.array(off), values))


def _batch_type(descriptor: Any) -> pa.DataType:
    """The Arrow datatype of the component that ``descriptor`` describes."""
    return getattr(rr.components, descriptor.component_type.split(".")[-1]
                   + "Batch")._ARROW_DATATYPE


def _vectors(x: np.ndarray, descriptor: Any) -> pa.Array:
    """Rows of float vectors (n, k) as the fixed-size float32 lists of the component
    ``descriptor`` describes (Position3D, HalfSize3D, Translation3D, …)."""
    dt = _batch_type(descriptor)
    flat = np.ascontiguousarray(x, np.float32).reshape(-1)
    return pa.FixedSizeListArray.from_arrays(pa.array(flat, pa.float32()), type=dt)


_TUID_TYPE = pa.binary(16)


def _tuid_words(base: int, numbers: np.ndarray) -> np.ndarray:
    """The TUIDs ``(base, n)`` (:func:`_tuid`) of ``numbers`` as big-endian words (n, 2)."""
    words = np.empty((len(numbers), 2), ">u8")
    words[:, 0] = int(base) & (2**64 - 1)
    words[:, 1] = np.asarray(numbers, np.uint64)
    return words


def _tuids(base: int, numbers: np.ndarray) -> pa.Array:
    """The 16-byte TUIDs ``(base, n)`` (:func:`_tuid`) of ``numbers``, as one Arrow array."""
    return pa.FixedSizeBinaryArray.from_buffers(_TUID_TYPE, len(numbers),
                                                [None, pa.py_buffer(_tuid_words(base, numbers))])


#: Field metadata of a chunk's row-id column (what ``Chunk.to_record_batch`` gives).
_ROW_ID_MD = {b"rerun:kind": b"control", b"ARROW:extension:name": b"rerun.datatypes.TUID",
              b"ARROW:extension:metadata": b'{"namespace":"row"}', b"rerun:is_sorted": b"true"}
#: The Sorbet schema version the 0.41 SDK stamps on a chunk's record batch.
SORBET_VERSION = b"0.1.4"


def _unit_lists(arr: pa.Array) -> pa.Array:
    """``arr`` as a list array (each element its own one-long list, as ``ComponentColumn``
    does by default) unless it is one already."""
    if isinstance(arr, pa.ListArray):
        return arr
    return pa.ListArray.from_arrays(pa.array(np.arange(len(arr) + 1, dtype=np.int32)), arr)


def _time_values(arr: pa.Array) -> np.ndarray:
    """An Arrow time column (int64, timestamp or duration in ns) as int64 nanoseconds."""
    if arr.null_count == 0:  # the usual case: the same 8-byte values, not copied
        return arr.view(pa.int64()).to_numpy()
    return np.asarray(arr.cast(pa.int64()).to_numpy(zero_copy_only=False), np.int64)


def _time_array(v: np.ndarray, typ: pa.DataType) -> pa.Array:
    """int64 nanoseconds ``v`` as an Arrow array of ``typ`` (int64, timestamp or duration)."""
    v = np.ascontiguousarray(v, np.int64)
    return pa.Array.from_buffers(typ, len(v), [None, pa.py_buffer(v)])


#: Chunk fields built once per process (an Arrow DataType hashes slowly: keyed by name
#: or descriptor, the type compared on use).
_FIELDS: dict[Any, pa.Field] = {}


def _index_field(name: str, typ: pa.DataType, is_sorted: bool) -> pa.Field:
    """The field of the timeline ``name`` (``rerun:`` index metadata)."""
    f = _FIELDS.get((name, is_sorted))
    if f is None or f.type != typ:
        md = {b"rerun:kind": b"index", b"rerun:index_name": name.encode()}
        if is_sorted:
            md[b"rerun:is_sorted"] = b"true"
        f = _FIELDS[(name, is_sorted)] = pa.field(name, typ, True, metadata=md)
    return f


def _component_field(d: Any, typ: pa.DataType) -> pa.Field:
    """The field of the component ``d`` (a descriptor) of type ``typ`` (``rerun:`` data
    metadata: component, archetype and component type)."""
    f = _FIELDS.get(d)
    if f is None or f.type != typ:
        md = {b"rerun:kind": b"data", b"rerun:component": d.component.encode()}
        if d.archetype is not None:
            md[b"rerun:archetype"] = d.archetype.encode()
        if d.component_type is not None:
            md[b"rerun:component_type"] = d.component_type.encode()
        f = _FIELDS[d] = pa.field(d.component, typ, True, metadata=md)
    return f


_OFF1 = pa.array([0, 1], pa.int32())  # the offsets of one row of one value
_ROW_ID_FIELD = pa.field("rerun.controls.RowId", pa.binary(16), False, metadata=_ROW_ID_MD)


class ChunkLog:
    """The chunks of a recording, built directly from the logged columns.

    A stand-in for :class:`rerun.RecordingStream` with the three calls the loggers here
    (and a blueprint's ``_log_to_stream``) use: ``set_time``, ``log`` and
    ``send_columns``, without the SDK's batcher, scratch file or wall clock, plus
    :meth:`columns`, ``send_columns`` taking ready Arrow arrays. Ids are deterministic: the
    n-th row logged gets the TUID ``(base, 2**40 + n)``, and the chunks, numbered by their
    first row, ``(base, k)`` — the numbering the renumbered SDK stream had — except a
    static style row alone in its chunk, whose chunk is built once per process with ids
    from its content (:func:`_style_chunk`; its row still counts in n and k). Every
    ``send_columns`` call is one chunk; ``log`` rows of one entity with the same
    components and timelines share one (as the batcher cut them). ``prefix`` goes before
    every entity path (arms side by side). Each chunk is assembled as the Arrow record
    batch the SDK's own chunk would give (row ids, timelines, component lists and their
    ``rerun:`` metadata) and handed to the SDK once (``Chunk.from_record_batch``).
    """

    def __init__(self, base: int, prefix: str = "") -> None:
        self.base, self.prefix = int(base), prefix
        self._rows = 0
        self._keys: dict[int, str] = {}  # row number -> style key (static style rows)
        self._time: dict[str, tuple[pa.DataType, int]] = {}
        self._groups: dict[tuple, list] = {}
        # (first row, path, [(timeline, type, int64 ns)], [(descriptor, list array)], rows)
        self._chunks: list[tuple[int, str, list, list, np.ndarray]] = []

    def set_time(self, timeline: str, *, sequence: int | None = None,
                 duration: np.timedelta64 | None = None,
                 timestamp: np.datetime64 | None = None) -> None:
        """The time of the following ``log`` rows on ``timeline`` (ns, or a sequence)."""
        if sequence is not None:
            self._time[timeline] = (pa.int64(), int(sequence))
        elif duration is not None:
            self._time[timeline] = (pa.duration("ns"),
                                    int(np.timedelta64(duration, "ns").astype(np.int64)))
        elif timestamp is not None:
            self._time[timeline] = (pa.timestamp("ns"),
                                    int(np.datetime64(timestamp, "ns").astype(np.int64)))
        else:
            raise TypeError("set_time needs a sequence, duration or timestamp")

    def log(self, path: str, entity: Any, static: bool = False) -> None:
        """One row of ``entity``'s components (an archetype or component batches)."""
        batches = (entity.as_component_batches() if hasattr(entity, "as_component_batches")
                   else entity)
        cols: dict[Any, pa.Array] = {}
        for b in batches:
            arr = b.as_arrow_array()
            if arr is not None:
                cols.setdefault(b.component_descriptor(), arr)  # the first wins, as in rr.log
        if static and isinstance(entity, _Row) and entity.key is not None:
            self._keys[self._rows] = entity.key
        self.row(path, cols, static)

    def row(self, path: str, cols: dict[Any, pa.Array], static: bool = False) -> None:
        """One row of component batches ``{descriptor: array}`` at the current time (or
        static): :meth:`log` without the archetype."""
        times = () if static else tuple(sorted(self._time.items()))
        key = (self.prefix + path, tuple(cols), tuple((n, t) for n, (t, _) in times))
        self._groups.setdefault(key, []).append(
            (self._rows, [v for _, (_, v) in times], list(cols.values())))
        self._rows += 1

    def send_columns(self, path: str, indexes: Iterable[Any], columns: Iterable[Any]) -> None:
        """One chunk of the columns, rows in order (:func:`rerun.send_columns`)."""
        self.columns(path, [(t.timeline_name(), t.as_arrow_array()) for t in indexes],
                     [(c.component_descriptor(), c.as_arrow_array()) for c in columns])

    def columns(self, path: str, times: Sequence[tuple[str, pa.Array]],
                comps: Sequence[tuple[Any, pa.Array]]) -> None:
        """One chunk: ``times`` (timeline name, Arrow int64/timestamp/duration array) and
        ``comps`` (descriptor, list array with one entry per row, or a plain array of one
        component per row). As ``Chunk.from_columns`` does, the rows are sorted (stably)
        by the alphabetically first timeline; no rows, no chunk."""
        tl = [(n, a.type, _time_values(a), a) for n, a in times]
        cl = [(d, _unit_lists(a)) for d, a in comps]
        lens = {len(v) for _, _, v, _ in tl} | {len(a) for _, a in cl}
        if len(lens) > 1:
            raise ValueError(f"{path}: columns of different lengths {sorted(lens)}")
        n = lens.pop() if lens else 0
        if not n:
            return
        if tl:
            first = min(tl, key=lambda x: x[0])[2]
            if np.any(first[1:] < first[:-1]):
                perm = np.argsort(first, kind="stable")
                tl = [(nm, t, v[perm]) for nm, t, v, _ in tl]
                take = pa.array(perm)
                cl = [(d, a.take(take)) for d, a in cl]
            else:  # the arrays as given (no nulls: their int64 values are ``v``)
                tl = [(nm, t, v, a if a.null_count == 0 and a.offset == 0 else None)
                      for nm, t, v, a in tl]
        self._chunks.append((self._rows, self.prefix + path, tl, cl,
                             self._rows + np.arange(n, dtype=np.uint64)))
        self._rows += n

    def chunks(self) -> list[Any]:
        """Every chunk, identified and in the order of its first row. A static style row
        alone in its chunk (:class:`_Row` with a key) gives the chunk built once per
        process for its entity and key (:func:`_style_chunk`: ids from the content, not
        from this log's base)."""
        built = self._built(lazy=True)
        ids = _tuid_words(self.base, (1 << 40) + np.arange(self._rows, dtype=np.uint64))
        out = []
        for k, (first, path, times, cols, numbers) in enumerate(built):
            key = self._keys.get(first) if not times and len(numbers) == 1 else None
            out.append(_style_chunk(path, key, cols) if key is not None
                       else self._chunk(k, path, times, cols, numbers, ids=ids))
        return out

    def _built(self, lazy: bool = False) -> list[tuple[int, str, list, list | None,
                                                          np.ndarray]]:
        """Every chunk's parts (first row, path, timelines, components, row numbers), in
        the order of the first row: chunk k of :meth:`chunks` is ``_chunk(k, *parts[1:])``.
        ``lazy``: the components of a style row whose chunk is built already are None."""
        built = list(self._chunks)
        for (path, descs, tl), rows in self._groups.items():
            if (lazy and len(rows) == 1 and not tl and rows[0][0] in self._keys
                    and (path, self._keys[rows[0][0]]) in _STYLE_CHUNKS):
                built.append((rows[0][0], path, [], None, np.array([rows[0][0]], np.uint64)))
                continue
            times = [(n, t, np.array([r[1][k] for r in rows], np.int64))
                     for k, (n, t) in enumerate(tl)]
            cols = []
            for k, d in enumerate(descs):
                parts = [r[2][k] for r in rows]
                if len(parts) == 1:
                    off = _OFF1 if len(parts[0]) == 1 else pa.array([0, len(parts[0])],
                                                                    pa.int32())
                else:
                    off = pa.array(np.concatenate([[0], np.cumsum([len(p) for p in parts])]),
                                   pa.int32())
                cols.append((d, pa.ListArray.from_arrays(
                    off, parts[0] if len(parts) == 1 else pa.concat_arrays(parts))))
            # rows of a group keep their logging order, as the SDK's batcher does
            built.append((rows[0][0], path, times, cols,
                          np.array([r[0] for r in rows], np.uint64)))
        built.sort(key=lambda x: x[0])
        return built

    def _chunk(self, k: int, path: str, times: list, cols: list, numbers: np.ndarray,
               ids: np.ndarray | None = None) -> Any:
        """The k-th chunk as the SDK's record batch: row ids, timelines (by name), then the
        components (by name), each with the ``rerun:`` field metadata. ``ids`` (optional)
        are the TUID words (:func:`_tuid_words`) of every row of the log, by row number."""
        fields = [_ROW_ID_FIELD]
        words = (_tuid_words(self.base, (1 << 40) + numbers) if ids is None
                 else ids[numbers[0]:numbers[-1] + 1] if _consecutive(numbers)
                 else ids[numbers])
        arrays = [pa.FixedSizeBinaryArray.from_buffers(_TUID_TYPE, len(words),
                                                       [None, pa.py_buffer(words)])]
        for tm in (sorted(times, key=_first) if len(times) > 1 else times):
            name, typ, v = tm[:3]  # (timeline, type, int64 ns[, the same as an Arrow array])
            fields.append(_index_field(name, typ, len(v) < 2 or not (v[1:] < v[:-1]).any()))
            arrays.append(tm[3] if len(tm) > 3 and tm[3] is not None
                          else _time_array(v, typ))
        for d, arr in (sorted(cols, key=_component_name) if len(cols) > 1 else cols):
            fields.append(_component_field(d, arr.type))
            arrays.append(arr)
        schema = pa.schema(fields, metadata={
            b"rerun:id": b"chunk_" + _tuid(self.base, k).hex().upper().encode(),
            b"rerun:entity_path": path.encode(), b"sorbet:version": SORBET_VERSION})
        rb = pa.RecordBatch.from_arrays(arrays, schema=schema)
        # what Chunk.from_record_batch(rb) does for one identified chunk, without its
        # reader wrapping
        return _Chunk(_ChunkInternal.from_record_batch(rb, "auto", [], None)[0])


#: The TUID base of the style chunks' ids (:func:`_style_chunk`): like the blueprint's,
#: a fixed base, so a style row's chunk is the same in every recording.
STYLE_BASE = 0x0D0D57E1E0000000
_STYLE_CHUNKS: dict[tuple[str, str], Any] = {}


def style_number(path: str, key: str) -> int:
    """The 40-bit number of the style row ``key`` at ``path``: its chunk id is
    ``(STYLE_BASE, n)`` and its row id ``(STYLE_BASE, 2**40 + n)`` (the first 5 bytes of
    the SHA-256 of path and key)."""
    return int.from_bytes(hashlib.sha256(f"{path}\n{key}".encode()).digest()[:5], "big")


def _style_chunk(path: str, key: str, cols: list | None) -> Any:
    """The static chunk of the style row ``key`` at ``path`` (components ``cols``), built
    once per process: a style row is the same in every recording, so its chunk and ids
    are (:func:`style_number`)."""
    chunk = _STYLE_CHUNKS.get((path, key))
    if chunk is None:
        assert cols is not None
        n = style_number(path, key)
        chunk = ChunkLog(STYLE_BASE)._chunk(n, path, [], cols, np.array([n], np.uint64))
        if len(_STYLE_CHUNKS) > 4096:
            _STYLE_CHUNKS.clear()
        _STYLE_CHUNKS[(path, key)] = chunk
    return chunk


def _first(x: tuple) -> Any:
    return x[0]


def _component_name(x: tuple) -> str:
    return x[0].component


def _consecutive(numbers: np.ndarray) -> bool:
    """Whether the row numbers (increasing: rows are numbered as logged) are one run
    n, n + 1, …"""
    return len(numbers) > 0 and int(numbers[-1]) - int(numbers[0]) == len(numbers) - 1


class _Row:
    """The component batches of one archetype row, converted once (:func:`_style`).

    ``key`` names a row whose content is fixed by it (a style row: the same for every
    recording); logged static, its chunk is built once per process and entity
    (:func:`_style_chunk`)."""

    __slots__ = ("batches", "key")

    def __init__(self, batches: list[_Col], key: str | None = None) -> None:
        self.batches, self.key = batches, key

    def as_component_batches(self) -> list[_Col]:
        return self.batches


_STYLES: dict[str, _Row] = {}


def _style(kind: Any, **fields: Any) -> _Row:
    """``kind.from_fields(**fields)`` (``kind(**fields)`` for SeriesLines) as its component
    batches, converted once per process for the same fields: the static style rows (colours,
    radii, names) are the same for every recording."""
    key = f"{kind.__name__}{sorted(fields.items())!r}"
    row = _STYLES.get(key)
    if row is None:
        row = _row_of(kind.from_fields(**fields) if hasattr(kind, "from_fields")
                      else kind(**fields))
        row.key = key
        if len(_STYLES) > 4096:
            _STYLES.clear()
        _STYLES[key] = row
    return row


def _series(rec: rr.RecordingStream, clock: _Clock, path: str, t: np.ndarray, y: np.ndarray,
            name: str, color: Sequence[int]) -> None:
    rec.log(path, _style(rr.SeriesLines, colors=[list(color)], names=[name]), static=True)
    t, y = np.asarray(t, float), np.asarray(y, float)
    ok = np.isfinite(t) & np.isfinite(y)
    t, y = t[ok], y[ok]
    if len(t):
        rec.send_columns(path, indexes=clock.columns(t), columns=[_column(
            rr.Scalars.descriptor_scalars(), pa.array(np.asarray(y, np.float64)))])


def _track(rec: rr.RecordingStream, clock: _Clock, path: str, t: np.ndarray, p: np.ndarray,
           color: Sequence[int], radius: float) -> None:
    t = np.asarray(t, float)
    p = np.asarray(p, float).reshape(-1, 3)
    if not len(t):
        return
    rec.log(path, _style(rr.Points3D, colors=[list(color)], radii=[radius]), static=True)
    d = rr.Points3D.descriptor_positions()
    rec.send_columns(path, indexes=clock.columns(t), columns=[_column(d, _vectors(p, d))])
    ok = np.all(np.isfinite(p), axis=1)
    rec.log(path + "_path", _Row([  # LineStrips3D([p[ok]], colors, radii), built directly
        _Col(rr.LineStrips3D.descriptor_strips(), _strips_arrow([p[ok]])),
        *_style(rr.LineStrips3D, colors=[list(color)], radii=[0.01]).batches]), static=True)


def _strips_arrow(strips: Sequence[np.ndarray]) -> pa.Array:
    """Line strips of any lengths as one Arrow LineStrip3D array.

    ``LineStrips3D.columns(strips=[...])`` converts a list strip by strip (≈20 µs each);
    building the list array directly is ~100× faster for thousands of strips.
    """
    lens = np.array([len(s) for s in strips], dtype=np.int32)
    offsets = np.concatenate([[0], np.cumsum(lens)]).astype(np.int32)
    flat = (np.concatenate([np.asarray(s, np.float32).reshape(-1, 3) for s in strips])
            if len(strips) else np.zeros((0, 3), np.float32))
    dt = rr.components.LineStrip3DBatch._ARROW_DATATYPE
    inner = pa.FixedSizeListArray.from_arrays(pa.array(flat.reshape(-1), pa.float32()),
                                              type=dt.value_type)
    return pa.ListArray.from_arrays(pa.array(offsets), inner, type=dt)


def _strips_flat(points: np.ndarray, lengths: np.ndarray) -> pa.Array:
    """Line strips given as their points concatenated (n, 3) and their lengths, as one
    Arrow LineStrip3D array (:func:`_strips_arrow` without the list)."""
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int32)
    dt = rr.components.LineStrip3DBatch._ARROW_DATATYPE
    inner = pa.FixedSizeListArray.from_arrays(
        pa.array(np.asarray(points, np.float32).reshape(-1), pa.float32()),
        type=dt.value_type)
    return pa.ListArray.from_arrays(pa.array(offsets), inner, type=dt)


def _valid_points(arrays: Sequence[Any], valid: Sequence[np.ndarray], dim: int
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row k's points: the finite rows of ``arrays[k]`` (reshaped to (m, dim)) where
    ``valid[k]`` (bool, one per point) holds, with their indices as keypoint ids. Returns
    the points concatenated (n, dim), their ids (n,) and each row's count; all rows at
    once when they have the same number of points, else row by row."""
    try:
        P = np.asarray(arrays, float).reshape(len(arrays), -1, dim)
        V = np.asarray(valid, bool).reshape(len(valid), -1)
        if V.shape != P.shape[:2]:
            raise ValueError("ragged")
    except ValueError:
        pos, ids, n = [], [], []
        for J, v in zip(arrays, valid, strict=True):
            J = np.asarray(J, float).reshape(-1, dim)
            idx = np.flatnonzero(np.asarray(v, bool).reshape(-1) & np.all(np.isfinite(J), axis=1))
            pos.append(J[idx])
            ids.append(idx)
            n.append(len(idx))
        return (np.concatenate(pos).reshape(-1, dim), np.concatenate(ids),
                np.array(n, np.int64))
    ok = V & np.all(np.isfinite(P), axis=2)
    r, c = np.nonzero(ok)  # row by row, points in order
    return P[r, c], c, ok.sum(axis=1)


def _points_columns(rec: rr.RecordingStream, clock: _Clock, path: str, kind: Any,
                    t: Sequence[float], arrays: Sequence[Any], valid: Sequence[np.ndarray],
                    dim: int) -> None:
    """Rows at ``t`` of one entity (:func:`_valid_points` of ``arrays``, ``valid``) in one
    send_columns call, as points of class 0 (the annotation context names and connects
    them)."""
    if not len(t):
        return
    pos, ids, n = _valid_points(arrays, valid, dim)
    ids = ids.astype(np.uint16)
    d = kind.descriptor_positions()
    rec.send_columns(path, indexes=clock.columns(np.asarray(t, float)), columns=[
        _column(d, _vectors(pos, d), n),
        _column(kind.descriptor_keypoint_ids(), pa.array(ids), n),
        _column(kind.descriptor_class_ids(), pa.array(np.zeros(len(ids), np.uint16)), n)])


def _log_people(rec: rr.RecordingStream, clock: _Clock, trace: ReplayTrace) -> None:
    """Joints as Points3D of class 0: the annotation context draws the COCO skeleton.

    One column per person (at the image stamps ``t_s``); a person who leaves the view is
    cleared at the first output without them."""
    shown: set[int] = set()
    rows: dict[int, tuple[list, list, list]] = {}
    for prec in trace.perception:
        now: set[int] = set()
        for pid, J, valid in prec.joints:
            t, Js, vs = rows.setdefault(int(pid), ([], [], []))
            t.append(float(prec.t_s))
            Js.append(J)
            vs.append(valid)
            now.add(int(pid))
        for pid in sorted(shown - now):
            clock.set(prec.t_s)
            rec.log(f"/world/people/{pid}", rr.Clear(recursive=True))
        shown = now
    for pid in sorted(rows):
        path = f"/world/people/{pid}/joints"
        rec.log(path, _style(rr.Points3D, radii=[0.025], colors=[_C_SKEL],
                             show_labels=False), static=True)
        _points_columns(rec, clock, path, rr.Points3D, *rows[pid], 3)


def _log_keypoints(rec: rr.RecordingStream, clock: _Clock, trace: ReplayTrace) -> None:
    """The pipeline's 2D keypoints at their image stamps: one column per person slot;
    the whole ``…/keypoints`` subtree is cleared at an output without a person."""
    rows: dict[int, tuple[list, list, list]] = {}
    for prec in trace.perception:
        kp = prec.keypoints
        if kp is None or not kp.persons:
            clock.set(prec.t_s)
            rec.log(IMAGE + "/keypoints", rr.Clear(recursive=True))
            continue
        for i, p in enumerate(kp.persons):
            t, uvs, scores = rows.setdefault(i, ([], [], []))
            t.append(float(prec.t_s))
            uvs.append(p.uv)
            scores.append(p.score)
    for i in sorted(rows):
        path = f"{IMAGE}/keypoints/{i}"
        rec.log(path, _style(rr.Points2D, colors=[_C_SKEL], radii=[3.0],
                             show_labels=False), static=True)
        t, uvs, scores = rows[i]
        try:  # a keypoint counts where its score is > 0
            valid: Any = np.asarray(scores, float).reshape(len(t), -1) > 0.0
        except ValueError:  # ragged
            valid = [np.asarray(sc, float).reshape(-1) > 0.0 for sc in scores]
        _points_columns(rec, clock, path, rr.Points2D, t, uvs, valid, 2)


def _log_candidates(rec: rr.RecordingStream, clock: _Clock, trace: ReplayTrace,
                    every: _Candidates | None = None) -> None:
    """Every candidate from t_visible until t_release + survival + :data:`FADE_S`.

    At each row time t a shown candidate is *surviving* (eq. 7: t_l < t < t_l + T_s),
    drawn bold under ``/world/candidates/surviving`` with its ivory tube
    (``…/envelopes``), or *faded* under ``/world/candidates/pruned``: not yet released
    (t ≤ t_l) or expired less than :data:`FADE_S` ago. Rows are at the perception
    outputs' ``t_visible_s`` and at the releases and expiries rounded up to a
    :data:`CANDIDATE_DT_S` grid, so the row count stays near the frame count however many
    candidates there are (each row holds every shown candidate). Rows × candidates are
    one boolean table, and the strips and spheres of each row are gathered from every
    candidate's samples, sampled once. ``every`` is the trace's :class:`_Candidates`, if
    already built.
    """
    every = _Candidates(trace) if every is None else every
    tab = every.subset(every.t_l + every.Ts + FADE_S > every.t_vis)  # not expired on arrival
    if not len(tab.t_vis):
        return
    lines, line_off, _ = tab.samples(RRD_TRAJ_STEP_S)
    centers, sph_off, radii = tab.samples(SPHERE_STEP_S)
    # logged as float32: converted once here, then gathered (the same values, half the bytes)
    lines, centers, radii = (lines.astype(np.float32), centers.astype(np.float32),
                             radii.astype(np.float32))
    t_on, t_l, t_off = tab.t_vis, tab.t_l, tab.t_l + tab.Ts
    grid = np.concatenate([t_l, t_off, t_off + FADE_S])
    grid = np.ceil(grid / CANDIDATE_DT_S - 1e-9) * CANDIDATE_DT_S
    rows = np.unique(np.concatenate([t_on, grid[grid > t_on.min()]]))
    T = rows[:, None]
    shown = (t_on <= T) & (t_off + FADE_S > T)
    live = shown & (t_l < T) & (t_off > T)
    pending = shown & ~live
    r_alive, alive = np.nonzero(live)  # row by row, candidates in index order
    faded = np.nonzero(pending)[1]
    n_env = np.bincount(r_alive, weights=np.diff(sph_off)[alive],
                        minlength=len(rows)).astype(np.int64)
    m = tab.margin_table(rows, live)
    near = np.flatnonzero(np.isfinite(m).any(axis=1))
    # nanargmin row by row (NaN counts as +inf; every row of ``near`` has a finite value)
    k = np.where(np.isnan(m[near]), np.inf, m[near]).argmin(axis=1).astype(np.int64)
    tc = clock.columns(rows)
    rec.log(CAND + "/surviving",
            _style(rr.LineStrips3D, colors=[_C_CAND], radii=[0.006]), static=True)
    rec.log(CAND + "/pruned",
            _style(rr.LineStrips3D, colors=[_C_FADED], radii=[0.0025]), static=True)
    rec.log(CAND + "/envelopes",
            _style(rr.Ellipsoids3D, colors=[_C_ENV], line_radii=[0.003]), static=True)
    strips = rr.LineStrips3D.descriptor_strips()
    for leaf, sel in (("surviving", alive), ("pruned", faded)):
        rec.send_columns(f"{CAND}/{leaf}", indexes=tc, columns=[_column(
            strips, _strips_flat(*_gather(lines, line_off, sel)),
            (live if leaf == "surviving" else pending).sum(axis=1))])
    rec.send_columns(CAND + "/envelopes", indexes=tc, columns=_spheres(
        _gather(centers, sph_off, alive)[0], _gather(radii, sph_off, alive)[0], n_env))
    if len(near):  # the tube that sets the risk margin: the one the planner must dodge
        nc = clock.columns(rows[near])
        rec.log(NEAREST + "/tube", _style(rr.Ellipsoids3D,
            colors=[_C_NEAR], line_radii=[0.004],
            fill_mode=rr.components.FillMode.TransparentFillMajorWireframe), static=True)
        c_near, n_near = _gather(centers, sph_off, k)
        rec.send_columns(NEAREST + "/tube", indexes=nc,
                         columns=_spheres(c_near, _gather(radii, sph_off, k)[0], n_near))
        rec.log(NEAREST + "/trajectory",
                _style(rr.LineStrips3D, colors=[_C_NEAR], radii=[0.02]), static=True)
        rec.send_columns(NEAREST + "/trajectory", indexes=nc, columns=[
            _column(strips, _strips_flat(*_gather(lines, line_off, k)))])


def _spheres(centers: np.ndarray, radii: np.ndarray, lengths: np.ndarray) -> list[_Col]:
    """Spheres (centres (n, 3), radii (n,)) as the Ellipsoids3D columns ``centers`` and
    ``half_sizes`` (the radius on every axis), cut into rows of ``lengths``."""
    c, h = rr.Ellipsoids3D.descriptor_centers(), rr.Ellipsoids3D.descriptor_half_sizes()
    return [_column(c, _vectors(centers, c), lengths),
            _column(h, _vectors(np.repeat(np.asarray(radii)[:, None], 3, axis=1), h), lengths)]


@njit(cache=True)
def _gather_kernel(flat: np.ndarray, offsets: np.ndarray, sel: np.ndarray,
                   out: np.ndarray) -> None:  # pragma: no cover - compiled
    j, m = 0, flat.shape[1]
    for s in sel:
        for i in range(offsets[s], offsets[s + 1]):
            for c in range(m):
                out[j, c] = flat[i, c]
            j += 1


def _gather(flat: np.ndarray, offsets: np.ndarray, sel: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """The segments ``sel`` (in that order) of ``flat``, cut at ``offsets``: their rows
    concatenated and their lengths (copied segment by segment, compiled: no index
    array)."""
    sel = np.asarray(sel, np.int64)
    offsets = np.asarray(offsets, np.int64)
    lens = (offsets[1:] - offsets[:-1])[sel]
    rows = np.ascontiguousarray(flat).reshape(len(flat), -1)
    out = np.empty((int(lens.sum()), rows.shape[1]), rows.dtype)
    if len(sel):
        _gather_kernel(rows, offsets, sel, out)
    return out.reshape((-1,) + flat.shape[1:]), lens


def _uav_at(trace: ReplayTrace, t: float) -> np.ndarray | None:
    if not len(trace.sim_t) or not trace.sim_t[0] <= t <= trace.sim_t[-1]:
        return None
    return np.array([np.interp(t, trace.sim_t, trace.sim_p[:, k]) for k in range(3)])


class _Candidates:
    """Every finite candidate of a trace as arrays (release time, state, survival, when it
    became visible), for margins at many times without rebuilding Python lists."""

    def __init__(self, trace: ReplayTrace, cands: Sequence[Any] | None = None,
                 visible: Sequence[float] | None = None) -> None:
        if cands is None:
            pairs = [(float(p.t_visible_s), c) for p in trace.perception
                     for c in p.new_candidates]
            keep = finite_candidates([c for _, c in pairs])
            visible = [v for (v, _), k in zip(pairs, keep, strict=True) if k]
            cands = [c for (_, c), k in zip(pairs, keep, strict=True) if k]
        n = len(cands)
        self.trace = trace
        self.t_vis = np.asarray(visible if visible is not None else np.zeros(n), float)
        self.t_l = np.array([float(c.t_release_s) for c in cands], float)
        self.Ts = np.array([float(c.survival_s) for c in cands], float)
        self.p0 = np.array([np.asarray(c.p0, float).reshape(3) for c in cands],
                           float).reshape(n, 3)
        self.v0 = np.array([np.asarray(c.v0, float).reshape(3) for c in cands],
                           float).reshape(n, 3)

    def subset(self, keep: np.ndarray) -> _Candidates:
        """The candidates where ``keep`` holds, in order."""
        out = object.__new__(_Candidates)
        out.trace = self.trace
        for name in ("t_vis", "t_l", "Ts", "p0", "v0"):
            setattr(out, name, getattr(self, name)[keep])
        return out

    def samples(self, step_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every candidate's flight sampled as :func:`sample_candidate` does (θ ∈ [0, T_s]
        every ``step_s``, end point included; eq. 2 and eq. 3 + R_s), all at once:
        (positions (n, 3) concatenated, offsets (N + 1,), radii (n,))."""
        Ts = np.maximum(self.Ts, 0.0)
        n = np.maximum(2, np.ceil(Ts / step_s - 1e-9).astype(np.int64) + 1)
        off = np.concatenate([[0], np.cumsum(n)])
        which = np.repeat(np.arange(len(n)), n)
        theta = np.minimum((np.arange(int(off[-1])) - off[:-1][which]) * step_s, Ts[which])
        a, b, g = self.trace.ivory
        p = predict(self.p0[which], self.v0[which], theta, gravity_of(self.trace))
        return p, off, radius(theta, float(a), float(b), float(g)) + float(
            self.trace.safety_radius_m)

    def margin_table(self, times: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """(len(times), N): :meth:`margins` of every candidate where ``mask`` holds (NaN
        elsewhere and where the simulated UAV has no sample), all at once."""
        trace, times = self.trace, np.asarray(times, float)
        out = np.full(mask.shape, np.nan)
        if not len(trace.sim_t):
            return out
        mask = mask & ((trace.sim_t[0] <= times) & (times <= trace.sim_t[-1]))[:, None]
        r, i = np.nonzero(mask)
        if not len(r):
            return out
        uav = np.array([np.interp(times[r], trace.sim_t, trace.sim_p[:, k]) for k in range(3)])
        a, b, g = trace.ivory
        dt = times[r] - self.t_l[i]  # θ = t − t_l (eqs. 2–4)
        pos = np.ascontiguousarray(predict(self.p0[i], self.v0[i], dt, gravity_of(trace)).T)
        out[r, i] = np.linalg.norm(uav - pos, axis=0) - (
            radius(dt, float(a), float(b), float(g)) + float(trace.safety_radius_m))
        return out

    def margins(self, idx: np.ndarray, t: float) -> np.ndarray:
        """:func:`candidate_margins` of the candidates ``idx`` at ``t``."""
        trace = self.trace
        uav = _uav_at(trace, t)
        if uav is None or not len(idx):
            return np.full(len(idx), np.nan)
        a, b, g = trace.ivory
        ts = ThreatSet(t_p=float(t), dt=float(t) - self.t_l[idx], p0=self.p0[idx],
                       v0=self.v0[idx], Ts=self.Ts[idx], alpha=float(a), beta=float(b),
                       gamma=float(g), R_s=float(trace.safety_radius_m),
                       gravity=gravity_of(trace))
        pos, _ = ts.state(ts.dt)  # θ = t − t_l for every candidate at once
        return np.linalg.norm(uav[:, None] - pos, axis=0) - (ts.radius(ts.dt) + ts.R_s)

    def risk_margins(self, times: np.ndarray) -> np.ndarray:
        """:meth:`risk_margin` at each of ``times``, all at once."""
        times = np.asarray(times, float)
        T = times[:, None]
        live = (self.t_vis <= T) & (self.t_l < T) & (self.t_l + self.Ts > T)
        m = self.margin_table(times, live)
        ok = live.any(axis=1)
        if len(self.trace.sim_t):
            ok &= (self.trace.sim_t[0] <= times) & (times <= self.trace.sim_t[-1])
        else:
            ok[:] = False
        out = np.full(len(times), np.nan)
        if ok.any():
            out[ok] = np.where(live[ok], m[ok], np.inf).min(axis=1)
        return out

    def risk_margin(self, t: float) -> float:
        """:func:`risk_margin` at ``t``."""
        live = np.flatnonzero((self.t_vis <= t) & (self.t_l < t) & (t < self.t_l + self.Ts))
        if not len(live) or _uav_at(self.trace, t) is None:
            return float("nan")
        return float(np.min(self.margins(live, t)))


def candidate_margins(trace: ReplayTrace, cands: Sequence[Any], t: float) -> np.ndarray:
    """‖p_UAV(t) − p_l(t)‖ − (R(θ) + R_s), θ = t − t_l (eqs. 2–4), for each candidate (NaN
    where the simulated UAV has no sample at ``t``)."""
    tab = _Candidates(trace, cands)
    return tab.margins(np.arange(len(cands)), t)


def risk_margin(trace: ReplayTrace, t: float) -> float:
    """min over the candidates surviving at ``t`` (eq. 7) of ‖p_UAV(t) − p_l(t)‖ −
    (R(θ) + R_s), θ = t − t_l (eqs. 2–4): how far the simulated UAV is outside the nearest
    ivory tube (negative inside); NaN without a surviving candidate or UAV sample. Only
    the candidates visible by ``t`` count."""
    return _Candidates(trace).risk_margin(t)


def _log_plans(rec: rr.RecordingStream, clock: _Clock, trace: ReplayTrace) -> None:
    plans = [p for p in trace.plans if p.accepted and len(p.positions)]
    if not plans:
        return
    rec.log("/world/plan", _style(rr.LineStrips3D, colors=[_C_PLAN], radii=[0.02]),
            static=True)
    rec.send_columns("/world/plan", indexes=clock.columns(np.array([p.t_active_s for p in plans])),
                     columns=[_column(rr.LineStrips3D.descriptor_strips(), _strips_arrow(
                         [np.asarray(p.positions, float) for p in plans]))])


def _ball_rows(trace: ReplayTrace) -> list[tuple[float, list]]:
    """(t_visible_s, ball threats) per perception output of a baseline trace; [] when the
    trace has no ball threat (a PAPT trace)."""
    rows = [(float(p.t_visible_s), [th for th in p.threats if getattr(th, "track_p", None)
                                    is not None]) for p in trace.perception]
    return rows if any(r for _, r in rows) else []


def _log_ball(rec: rr.RecordingStream, clock: _Clock, trace: ReplayTrace) -> None:
    """The baseline's confirmed tracks, predictions and boxes (module doc)."""
    rows = _ball_rows(trace)
    if not rows:
        return
    tc = clock.columns(np.array([t for t, _ in rows]))
    n = [len(r) for _, r in rows]
    ths = [th for _, r in rows for th in r]
    pos = np.array([np.asarray(th.track_p, float) for th in ths]).reshape(-1, 3)
    rec.log("/world/baseline/tracks", _style(rr.Points3D, colors=[_C_BALL], radii=[0.06]),
            static=True)
    rec.send_columns("/world/baseline/tracks", indexes=tc, columns=rr.Points3D.columns(
        positions=pos, labels=[f"track {th.track_id}" for th in ths]).partition(n))
    rec.log("/world/baseline/predictions",
            _style(rr.LineStrips3D, colors=[_C_BALL], radii=[0.01]), static=True)
    rec.send_columns("/world/baseline/predictions", indexes=tc, columns=rr.LineStrips3D.columns(
        strips=_strips_arrow([np.asarray(th.p, float) for th in ths])).partition(n))
    boxed = [[th for th in r if th.box is not None] for _, r in rows]
    b = np.array([th.box for r in boxed for th in r], float).reshape(-1, 4)
    rec.log(IMAGE + "/baseline_boxes", _style(rr.Boxes2D, colors=[_C_BALL]), static=True)
    rec.send_columns(IMAGE + "/baseline_boxes", indexes=tc, columns=rr.Boxes2D.columns(
        centers=0.5 * (b[:, :2] + b[:, 2:]), half_sizes=0.5 * (b[:, 2:] - b[:, :2]))
        .partition([len(r) for r in boxed]))


def _log_pinholes(rec: rr.RecordingStream, K: np.ndarray, width: int, height: int,
                  stride: int = DEPTH_STRIDE) -> None:
    """Static pinholes of the colour image and of the depth, subsampled by ``stride``
    (1: the recording's PNGs at full resolution; aligned depth has the colour's
    intrinsics)."""
    K = np.asarray(K, float)
    image, depth = _pinhole_rows(K.tobytes(), int(width), int(height), int(stride))
    rec.log(IMAGE, image, static=True)
    rec.log(DEPTH, depth, static=True)


@functools.lru_cache(maxsize=64)
def _pinhole_rows(K_bytes: bytes, width: int, height: int, s: int) -> tuple[_Row, _Row]:
    """The two pinholes' rows (:func:`_log_pinholes`) of a camera, converted once per
    process, camera and depth stride ``s``."""
    K = np.frombuffer(K_bytes, float).reshape(3, 3)
    Kd = K.copy()
    Kd[:2] /= s
    cam = f"{K_bytes.hex()}/{width}x{height}"
    return (_row_of(rr.Pinhole(image_from_camera=K, resolution=[width, height],
                               camera_xyz=rr.ViewCoordinates.RDF), f"Pinhole/image/{cam}"),
            _row_of(rr.Pinhole(image_from_camera=Kd, resolution=[-(-width // s),
                                                                 -(-height // s)],
                               camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=0.3),
                    f"Pinhole/depth/{s}/{cam}"))


def _row_of(arch: Any, key: str | None = None) -> _Row:
    """An archetype's component batches (the non-empty ones), converted once; ``key``
    as in :class:`_Row`."""
    return _Row([_Col(b.component_descriptor(), b.as_arrow_array())
                 for b in arch.as_component_batches() if b.as_arrow_array() is not None], key)


def _view_frames(frames: Iterable[RgbdFrame | ViewFrame]) -> tuple[list[ViewFrame], int]:
    """The frames as :class:`ViewFrame` (each as its :func:`view_frame`, unless it is one
    already) and the stride of their depth: 1 when every depth frame carries the
    recording's PNG (logged as it is: :func:`~dodgelab.export.view.png_passes`), else
    :data:`DEPTH_STRIDE`, the PNGs of a mixed stream then decoded and subsampled as any
    other depth (:func:`_png_as_sub`): one depth pinhole fits every depth image."""
    views = [fr if isinstance(fr, ViewFrame) else view_frame(fr, i)
             for i, fr in enumerate(frames)]
    png = any(v.depth_png is not None for v in views)
    if not png or all(v.depth_sub is None for v in views):
        return views, 1 if png else DEPTH_STRIDE
    return [_png_as_sub(v) if v.depth_png is not None else v for v in views], DEPTH_STRIDE


def _png_as_sub(vf: ViewFrame) -> ViewFrame:
    """``vf`` with its depth PNG decoded as perception decodes it
    (:func:`dodgelab.log.decode.png_pixels`) to metres (mm × 1e-3 in float32) and
    subsampled by :data:`DEPTH_STRIDE` (a new ViewFrame): ≈ 1 ms a 640x480 frame, paid
    only in a stream where some depth frames pass their PNG and others do not."""
    import dataclasses

    from dodgelab.log.decode import png_pixels

    mm = png_pixels(np.frombuffer(vf.depth_png, np.uint8))
    m = np.multiply(mm, np.float32(1e-3), dtype=np.float32)
    return dataclasses.replace(vf, depth_png=None,
                               depth_sub=m[::DEPTH_STRIDE, ::DEPTH_STRIDE].copy())


def _log_frames(rec: rr.RecordingStream, clock: _Clock, trace: ReplayTrace,
                frames: Sequence[ViewFrame], pinhole_done: bool, stride: int) -> None:
    """Camera poses, JPEG colour images and depth (the recording's PNGs when ``stride``
    is 1, else subsampled: :func:`_view_frames`) at the frames' stamps, sent as one
    column each."""
    pose_t, pose_T, rgb_t, rgb, media, depth_t, depth = [], [], [], [], [], [], []
    png_t, png = [], []
    for vf in frames:
        if not pinhole_done and vf.camera is not None:
            _log_pinholes(rec, vf.camera.K, vf.camera.width, vf.camera.height, stride)
            pinhole_done = True
        if vf.T_world_cam is not None:
            pose_t.append(vf.stamp_ns)
            pose_T.append(np.asarray(vf.T_world_cam, float))
        if vf.rgb_encoded is not None:  # the log's own JPEG/PNG bytes, passed through
            rgb_t.append(vf.stamp_ns)
            media.append(vf.rgb_encoded[0])
            rgb.append(vf.rgb_encoded[1])
        if vf.depth_sub is not None:
            depth_t.append(vf.stamp_ns)
            depth.append(vf.depth_sub)
        elif vf.depth_png is not None:
            png_t.append(vf.stamp_ns)
            png.append(vf.depth_png)
    if pose_t:
        T = np.stack(pose_T)
        tr, mat = rr.Transform3D.descriptor_translation(), rr.Transform3D.descriptor_mat3x3()
        rec.send_columns("/world/camera", indexes=clock.columns_ns(pose_t), columns=[
            _column(tr, _vectors(T[:, :3, 3], tr)),
            _column(mat, _vectors(T[:, :3, :3].transpose(0, 2, 1).reshape(-1, 9), mat))])
    if rgb_t:
        one = len(set(media)) == 1  # one media type (the usual case): logged once, static
        if one:
            rec.log(IMAGE + "/rgb", _style(rr.EncodedImage, media_type=media[0]),
                    static=True)
        blobs = _blobs(rgb)
        rec.send_columns(IMAGE + "/rgb", indexes=clock.columns_ns(rgb_t),
                         columns=[_column(rr.EncodedImage.descriptor_blob(), blobs)] if one else
                         rr.EncodedImage.columns(blob=blobs, media_type=media))
    if depth_t:
        rec.log(DEPTH + "/image", _style(rr.DepthImage, meter=1000.0, colormap="turbo"),
                static=True)
        rec.send_columns(DEPTH + "/image", indexes=clock.columns_ns(depth_t), columns=[
            _column(rr.DepthImage.descriptor_buffer(), _depth_mm(depth)),
            _column(rr.DepthImage.descriptor_format(), _u16_formats(depth))])
    if png_t:  # the recording's bytes: uint16 mm (meter 1000), no decode, no re-encode
        rec.log(DEPTH + "/image", _style(rr.EncodedDepthImage, media_type="image/png",
                                         meter=1000.0, colormap="turbo"), static=True)
        rec.send_columns(DEPTH + "/image", indexes=clock.columns_ns(png_t), columns=[
            _column(rr.EncodedDepthImage.descriptor_blob(), _blobs(png))])


def _u16_formats(images: Sequence[np.ndarray]) -> pa.Array:
    """The ImageFormat (width, height, U16) of each image, one conversion per distinct
    shape (the column built once per process and sequence of shapes)."""
    return _u16_formats_of(tuple(m.shape[:2] for m in images))


@functools.lru_cache(maxsize=64)
def _u16_formats_of(shapes: tuple[tuple[int, int], ...]) -> pa.Array:
    uniq = sorted(set(shapes))
    fmt = rr.components.ImageFormatBatch([rr.components.ImageFormat(
        width=w, height=h, channel_datatype="U16") for h, w in uniq]).as_arrow_array()
    return fmt.take(pa.array([uniq.index(sh) for sh in shapes], pa.int64()))


def _blobs(parts: Sequence[bytes]) -> pa.Array:
    """Byte strings as one Arrow Blob array (the ``bytes`` list converted at once)."""
    lens = np.fromiter((len(b) for b in parts), np.int64, len(parts))
    off = np.concatenate([[0], np.cumsum(lens)]).astype(np.int32)
    flat = np.frombuffer(b"".join(parts), np.uint8)
    return pa.ListArray.from_arrays(pa.array(off), pa.array(flat),
                                    type=rr.components.BlobBatch._ARROW_DATATYPE)


@njit(cache=True)
def _mm_kernel(m: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover - compiled
    k1000, half, top = np.float32(1000.0), np.float32(0.5), np.float32(65535.0)
    for i in range(m.shape[0]):
        v = m[i] * k1000 + half  # float32 throughout, no fast-math: numpy's rounding
        if not np.isfinite(v) or v <= 0:
            out[i] = 0
        elif v >= top:
            out[i] = 65535
        else:
            out[i] = np.uint16(v)  # truncated, as astype


def _depth_mm(depth: Sequence[np.ndarray]) -> pa.Array:
    """Depth images (m, float32) as uint16 mm images, one Blob each: round half up
    (+ 0.5, truncated), NaN/±inf → 0, clipped to [0, 65535]; one pass of a compiled
    kernel over each, into one buffer."""
    n = [m.size for m in depth]
    off = np.concatenate([[0], np.cumsum(n)]).astype(np.int64)
    mm = np.empty(int(off[-1]), np.uint16)
    for k, m in enumerate(depth):  # each image straight into its slice (no float copy)
        _mm_kernel(np.ascontiguousarray(m, np.float32).reshape(-1), mm[off[k]:off[k + 1]])
    return pa.ListArray.from_arrays(pa.array((2 * off).astype(np.int32)),
                                    pa.array(mm.view(np.uint8)),
                                    type=rr.components.ImageBufferBatch._ARROW_DATATYPE)


@functools.cache
def _skeleton_context() -> rr.AnnotationContext:
    """Class 0 = person: COCO-17 joint names (shown on hover) and the skeleton's edges
    (built once: 0.9 ms of archetype conversion, the same for every recording)."""
    return rr.AnnotationContext([rr.ClassDescription(
        info=rr.AnnotationInfo(id=0, label="person", color=_C_SKEL),
        keypoint_annotations=[rr.AnnotationInfo(id=i, label=n) for i, n in enumerate(COCO17)],
        keypoint_connections=[(int(i), int(j)) for i, j in COCO17_EDGES],
    )])


def _interp3(t: float, ts: np.ndarray, ps: np.ndarray) -> np.ndarray | None:
    ts, ps = np.asarray(ts, float), np.asarray(ps, float).reshape(-1, 3)
    if not len(ts) or not ts[0] <= t <= ts[-1]:
        return None
    return np.array([np.interp(t, ts, ps[:, k]) for k in range(3)])


def _log_closest(rec: rr.RecordingStream, trace: ReplayTrace) -> None:
    """The closest approach: a segment UAV–projectile at its time, labelled with d_min."""
    t = trace.events.get("closest_approach")
    if t is None or not np.isfinite(t):
        return
    u = _interp3(float(t), trace.sim_t, trace.sim_p)
    q = _interp3(float(t), trace.projectile_t, trace.projectile_p)
    if u is None or q is None:
        return
    d = float(np.linalg.norm(u - q))
    # LineStrips3D([[u, q]], colors, radii, labels, show_labels=True), built directly
    rec.log("/world/closest_approach", _Row([
        _Col(rr.LineStrips3D.descriptor_strips(), _strips_arrow([np.stack([u, q])])),
        _Col(rr.LineStrips3D.descriptor_labels(),
             pa.array([f"closest {d:.2f} m at {float(t):.2f} s"], pa.string())),
        *_style(rr.LineStrips3D, colors=[_C_CLOSEST], radii=[0.01],
                show_labels=True).batches]), static=True)


_TEXT = rr.TextLog.descriptor_text()


@functools.cache
def _fixed_rows() -> tuple[_Row, _Row]:
    """The world's axes (Z up) and the skeleton's annotation context, as style rows."""
    return (_row_of(rr.ViewCoordinates.RIGHT_HAND_Z_UP, "ViewCoordinates/RIGHT_HAND_Z_UP"),
            _row_of(_skeleton_context(), "AnnotationContext/COCO17"))


_INFO = _row_of(rr.TextLog.from_fields(level=rr.TextLogLevel.INFO))


def _log_trace(rec: rr.RecordingStream, trace: ReplayTrace,
               frames: Iterable[RgbdFrame] | None,
               sim_color: Sequence[int] | None = None, arm: str | None = None) -> None:
    clock = _Clock(rec, trace.t0_ns)

    def style(name: str, color: Sequence[int]) -> tuple[str, Sequence[int]]:
        # arms side by side: each arm's series in its UAV's colour, named after the arm
        return (f"{arm}: {name}", sim_color or color) if arm else (name, color)

    rec.log("/world", _fixed_rows()[0], static=True)
    ctx = _fixed_rows()[1]
    rec.log("/world/people", ctx, static=True)
    rec.log(IMAGE + "/keypoints", ctx, static=True)
    views, stride = _view_frames(frames) if frames is not None else (None, DEPTH_STRIDE)
    pinhole = trace.camera_K is not None and trace.camera_size is not None
    if pinhole:
        w, h = trace.camera_size  # type: ignore[misc]
        _log_pinholes(rec, np.asarray(trace.camera_K), w, h, stride)
    if trace.goal is not None:
        d = rr.Points3D.descriptor_positions()  # Points3D([goal], colors, radii), directly
        rec.log("/world/goal", _Row([
            _Col(d, _vectors(np.asarray(trace.goal, float).reshape(1, 3), d)),
            *_style(rr.Points3D, colors=[_C_PLAN], radii=[0.05]).batches]), static=True)
    _track(rec, clock, "/world/uav/sim", trace.sim_t, trace.sim_p, sim_color or _C_SIM, 0.12)
    _track(rec, clock, "/world/uav/recorded", trace.recorded_t, trace.recorded_p, _C_REC, 0.08)
    _track(rec, clock, "/world/projectile", trace.projectile_t, trace.projectile_p, _C_PRO, 0.05)
    _log_closest(rec, trace)
    _series(rec, clock, "/metrics/distance", trace.distance_t, trace.distance,
            *style("UAV–projectile distance (m)", _C_PRO))
    pr = trace.perception
    tv = np.array([p.t_visible_s for p in pr], float)
    _series(rec, clock, "/metrics/surviving", tv,
            np.array([p.surviving for p in pr], float), *style("surviving candidates", _C_CAND))
    every = _Candidates(trace)
    margin = every.risk_margins(tv)
    ok = np.isfinite(margin)
    _series(rec, clock, "/metrics/risk_margin", tv[ok], margin[ok],
            *style("risk margin (m)", _C_CLOSEST))
    pl = trace.plans
    _series(rec, clock, "/metrics/solve_ms", np.array([p.t_s for p in pl]),
            np.array([p.solve_ms for p in pl], float), *style("solve time (ms)", _C_PLAN))
    _log_people(rec, clock, trace)
    _log_candidates(rec, clock, trace, every)
    _log_plans(rec, clock, trace)
    _log_ball(rec, clock, trace)
    _log_keypoints(rec, clock, trace)
    for name, t in sorted(((k, v) for k, v in trace.events.items()
                           if v is not None and np.isfinite(v)), key=lambda kv: (kv[1], kv[0])):
        clock.set(float(t))
        # TextLog(text, level=INFO), built directly
        rec.log("/events", _Row([_Col(_TEXT, pa.array([f"{name} at {float(t):.3f} s"],
                                                      pa.string())), _INFO.batches[0]]))
    if views is not None:
        _log_frames(rec, clock, trace, views, pinhole, stride)


#: Chunks are cut only by size/row limits far above a replay's and by explicit flushes,
#: never by the batcher's wall-clock tick, so two runs cut the same chunks.
_BATCHER = dict(flush_tick=1e9, flush_num_bytes=1 << 40, flush_num_rows=1 << 40)


def _batcher() -> rr.ChunkBatcherConfig:
    return rr.ChunkBatcherConfig(flush_tick=timedelta(seconds=_BATCHER["flush_tick"]),
                                 flush_num_bytes=_BATCHER["flush_num_bytes"],
                                 flush_num_rows=_BATCHER["flush_num_rows"])


def _tuid(base: int, n: int) -> bytes:
    """A 16-byte Rerun TUID: ``base`` (the trial's t0, ns) then a counter."""
    return ((int(base) & (2**64 - 1)) << 64 | int(n)).to_bytes(16, "big")


def _renumbered(chunks: Sequence[Any], base: int) -> list[Any]:
    """``chunks`` with row and chunk ids replaced by deterministic TUIDs.

    The SDK mints ids from the wall clock; the new row ids keep the logging order (rank
    of the original row id) so latest-at queries resolve exactly as before, and chunks
    are numbered by their first row.
    """
    from rerun.chunk import Chunk

    rbs = [c.to_record_batch() for c in chunks]

    def key(rb: pa.RecordBatch) -> tuple:
        # the recording's properties are sent from two threads: order them by content
        if rb.schema.metadata[b"rerun:entity_path"] == b"/__properties":
            return (0, tuple(rb.schema.names), b"")
        # rows get their ids in logging order (one thread); chunk ids in batcher order
        return (1, (), min(rb.column(0).cast(pa.binary()).to_pylist(), default=b""))

    def row_keys(rb: pa.RecordBatch) -> list[tuple]:
        k = key(rb)
        ids = rb.column(0).cast(pa.binary()).to_pylist()
        return [(k[0], k[1], i if k[0] == 0 else b) for i, b in enumerate(ids)]

    rows = sorted(rk for rb in rbs for rk in row_keys(rb))
    rank = {rk: i for i, rk in enumerate(rows)}
    cid = {k: i for i, k in enumerate(sorted(key(rb) for rb in rbs))}
    out: list[Any] = []
    for rb in rbs:
        ids = pa.array([_tuid(base, (1 << 40) + rank[rk]) for rk in row_keys(rb)],
                       pa.binary(16))
        md = dict(rb.schema.metadata)
        md[b"rerun:id"] = b"chunk_" + _tuid(base, cid[key(rb)]).hex().upper().encode()
        schema = pa.schema(list(rb.schema), metadata=md)
        out += Chunk.from_record_batch(pa.RecordBatch.from_arrays([ids, *rb.columns[1:]],
                                                                  schema=schema))
    return sorted(out, key=lambda c: c.id)  # the SDK writes chunks in no fixed order


#: The blueprint's rows and chunks are numbered from this fixed TUID base, not from the
#: trial's t0 (they are another store's ids): the default layout is then the same chunks
#: for every trial but the 3D eye's, built once per process (:func:`blueprint_chunks`).
BLUEPRINT_BASE = 0x0D0D6E1AB0000000


def _blueprint_log(bp: rrb.Blueprint) -> ChunkLog:
    """``bp``'s rows (at ``blueprint`` = 0) in a :class:`ChunkLog` from
    :data:`BLUEPRINT_BASE`."""
    log = ChunkLog(BLUEPRINT_BASE)
    log.set_time("blueprint", sequence=0)
    bp._log_to_stream(log)  # type: ignore[arg-type]
    return log


#: The eye the cached layout is built with; every call replaces its rows (see below).
_PLACEHOLDER_EYE = dict(position=[0.0, -5.0, 1.0], look_target=[0.0, 0.0, 0.0],
                        eye_up=[0.0, 0.0, 1.0])


@functools.lru_cache(maxsize=16)
def _blueprint_template(roots: tuple[str, ...], timeline: str, with_eye: bool
                        ) -> tuple[list, list]:
    """The parts and chunks of :func:`default_blueprint` (with a placeholder eye when
    ``with_eye``), built once per process and layout."""
    eye = rrb.EyeControls3D(**_PLACEHOLDER_EYE) if with_eye else None
    log = _blueprint_log(default_blueprint(roots, timeline, eye))
    built = log._built()
    return built, [log._chunk(k, *b[1:]) for k, b in enumerate(built)]


def blueprint_chunks(roots: Sequence[str] = ("",), timeline: str = "trial_time",
                     eye: rrb.EyeControls3D | None = None) -> list[Any]:
    """The chunks of ``default_blueprint(roots, timeline, eye)``, ids from
    :data:`BLUEPRINT_BASE`: the layout's chunks are built once per process and only the
    rows of the eye (one per 3D view that has it) are built per call, with the ids the
    placeholder eye's rows had (the same chunks as building the whole blueprint anew)."""
    built, chunks = _blueprint_template(tuple(roots), timeline, eye is not None)
    out = list(chunks)
    if eye is None:
        return out
    cols: dict[Any, pa.Array] = {}
    for b in eye.as_component_batches():
        arr = b.as_arrow_array()
        if arr is not None:
            cols.setdefault(b.component_descriptor(), arr)
    # the eye's chunks, kept for the next call with the same layout and eye (the replays
    # of one trial with several planners share the eye)
    key = (tuple(roots), timeline, tuple((d.component, str(a.type), repr(a.to_pylist()))
                                         for d, a in cols.items()))
    eyes = _EYE_CHUNKS.get(key)
    if eyes is None:
        log = ChunkLog(BLUEPRINT_BASE)
        eyes = {k: log._chunk(k, path, times, [
                    (d, pa.ListArray.from_arrays(pa.array([0, len(a)], pa.int32()), a))
                    for d, a in cols.items()], numbers)
                for k, (_, path, times, _, numbers) in enumerate(built)
                if path.endswith("/EyeControls3D")}
        if len(_EYE_CHUNKS) > 64:
            _EYE_CHUNKS.clear()
        _EYE_CHUNKS[key] = eyes
    for k, chunk in eyes.items():
        out[k] = chunk
    return out


_EYE_CHUNKS: dict[tuple, dict[int, Any]] = {}


def _blueprint_storage(blueprint: rrb.Blueprint | Sequence[Any]) -> Any:
    """The blueprint (a :class:`rerun.blueprint.Blueprint`, or its chunks from
    :func:`blueprint_chunks`) as an in-memory blueprint store with deterministic ids (from
    :data:`BLUEPRINT_BASE`), sent in order."""
    chunks = (_blueprint_log(blueprint).chunks() if isinstance(blueprint, rrb.Blueprint)
              else blueprint)
    stream = rr.RecordingStream._from_native(rr.bindings.new_blueprint(  # type: ignore[attr-defined]
        application_id=APPLICATION_ID, make_default=False, make_thread_default=False,
        default_enabled=True))
    stream.send_chunks(list(chunks))  # one call, pushed to the batcher in order
    stream.flush()
    return stream.memory_recording().storage


#: Seed of the xxHash32 checksum of the RRD footer (the RRD stream format's constant).
RRD_FOOTER_SEED = 7850921


@njit(cache=True)
def _xxh32_kernel(data: np.ndarray, seed: int) -> int:  # pragma: no cover - compiled
    p1, p2, p3, p4, p5 = 2654435761, 2246822519, 3266489917, 668265263, 374761393
    m = 0xFFFFFFFF
    n = data.shape[0]
    i = 0
    if n >= 16:
        v1 = (seed + p1 + p2) & m
        v2 = (seed + p2) & m
        v3 = seed & m
        v4 = (seed - p1) & m
        while i + 16 <= n:  # four little-endian 32-bit lanes per 16-byte stripe
            w0 = (np.int64(data[i]) | np.int64(data[i + 1]) << 8
                  | np.int64(data[i + 2]) << 16 | np.int64(data[i + 3]) << 24)
            w1 = (np.int64(data[i + 4]) | np.int64(data[i + 5]) << 8
                  | np.int64(data[i + 6]) << 16 | np.int64(data[i + 7]) << 24)
            w2 = (np.int64(data[i + 8]) | np.int64(data[i + 9]) << 8
                  | np.int64(data[i + 10]) << 16 | np.int64(data[i + 11]) << 24)
            w3 = (np.int64(data[i + 12]) | np.int64(data[i + 13]) << 8
                  | np.int64(data[i + 14]) << 16 | np.int64(data[i + 15]) << 24)
            x = (v1 + w0 * p2) & m
            v1 = (((x << 13) | (x >> 19)) & m) * p1 & m
            x = (v2 + w1 * p2) & m
            v2 = (((x << 13) | (x >> 19)) & m) * p1 & m
            x = (v3 + w2 * p2) & m
            v3 = (((x << 13) | (x >> 19)) & m) * p1 & m
            x = (v4 + w3 * p2) & m
            v4 = (((x << 13) | (x >> 19)) & m) * p1 & m
            i += 16
        h = ((((v1 << 1) | (v1 >> 31)) & m) + (((v2 << 7) | (v2 >> 25)) & m)
             + (((v3 << 12) | (v3 >> 20)) & m) + (((v4 << 18) | (v4 >> 14)) & m)) & m
    else:
        h = (seed + p5) & m
    h = (h + n) & m
    while i + 4 <= n:
        w0 = (np.int64(data[i]) | np.int64(data[i + 1]) << 8
              | np.int64(data[i + 2]) << 16 | np.int64(data[i + 3]) << 24)
        x = (h + w0 * p3) & m
        h = (((x << 17) | (x >> 15)) & m) * p4 & m
        i += 4
    while i < n:
        x = (h + np.int64(data[i]) * p5) & m
        h = (((x << 11) | (x >> 21)) & m) * p1 & m
        i += 1
    h ^= h >> 15
    h = h * p2 & m
    h ^= h >> 13
    h = h * p3 & m
    return h ^ (h >> 16)


def xxh32_fast(data: bytes, seed: int) -> int:
    """xxHash32 of ``data`` (the published XXH32 algorithm), compiled: the footer of a replay
    is ~100 KB (0.1 s in plain Python; the tests keep a plain-Python reference)."""
    return int(_xxh32_kernel(np.frombuffer(data, np.uint8), int(seed)))


def _scrub_file(path: Path, blueprint_id: str) -> None:
    """Make the last wall-clock and hash-order bytes of an RRD file deterministic, in place.

    Zeroes the TUIDs of the store-info messages, gives the blueprint store (whose id the
    SDK draws at random) the fixed id ``rec_<blueprint_id>`` (same length) wherever it
    occurs outside the compressed payloads, and puts the footer in canonical order
    (:func:`canonical_footer`, which recomputes its checksum). Only the message headers,
    the store's small messages and the footer are read: the chunks stay where the SDK
    wrote them.
    """
    fixed = ("rec_" + blueprint_id[:32]).encode()
    with open(path, "r+b") as f:
        size = f.seek(0, os.SEEK_END)
        if size < 28:
            return
        # the headers are walked in a map of the file (no read call per message); every
        # patch keeps the message's length, so it is written in place
        with mmap.mmap(f.fileno(), size) as mm:
            off, ids, kind = 12, set(), -1  # RRD stream header: FourCC, version, options
            pending: list[tuple[int, int]] = []  # (payload offset, length) of the messages
            # to scan for the ids (once all are known)
            while off + 16 <= size:
                kind, length = struct.unpack_from("<QQ", mm, off)
                p = off + 16
                if kind == 0:  # end of stream; its payload is the footer
                    break
                head = mm[p:p + min(length, 96)]
                if kind == 1 and head[:3] == b"\x0a\x12\x09" and head[11] == 0x11:
                    mm[p + 3:p + 11] = bytes(8)
                    mm[p + 12:p + 20] = bytes(8)
                    ids.update(re.findall(rb"rec_[0-9a-f]{32}", mm[p:p + length]))
                    pending.append((p, length))
                elif any(rid in head for rid in ids) or kind == 3:
                    pending.append((p, length))
                off = p + length
            for p, n in pending:
                body = mm[p:p + n]
                new = body
                for rid in ids:
                    new = new.replace(rid, fixed)
                if new != body:
                    mm[p:p + n] = new
            if off + 16 > size or kind != 0:
                return
            tail = mm[off:]
        for rid in ids:
            tail = tail.replace(rid, fixed)
        f.seek(off)
        f.write(_canonical_tail(tail, off))
        f.truncate()


def _pb_fields(buf: bytes) -> list[tuple[int, int, bytes]]:
    """The top-level fields of a protobuf message: (field number, wire type, raw value)."""
    out, i = [], 0

    def varint(i: int) -> tuple[int, int]:
        v = s = 0
        while True:
            x = buf[i]
            v |= (x & 0x7F) << s
            i, s = i + 1, s + 7
            if x < 0x80:
                return v, i

    while i < len(buf):
        key, i = varint(i)
        num, wt = key >> 3, key & 7
        if wt == 0:
            j = i
            _, i = varint(i)
            out.append((num, wt, buf[j:i]))
        elif wt == 2:
            n, i = varint(i)
            out.append((num, wt, buf[i:i + n]))
            i += n
        elif wt in (1, 5):
            n = 8 if wt == 1 else 4
            out.append((num, wt, buf[i:i + n]))
            i += n
        else:
            raise ValueError(f"protobuf wire type {wt} not expected in an RRD footer")
    return out


def _pb_varint(v: int) -> bytes:
    out = bytearray()
    while True:
        out.append((v & 0x7F) | (0x80 if v > 0x7F else 0))
        v >>= 7
        if not v:
            return bytes(out)


def _pb_encode(fields: Sequence[tuple[int, int, bytes]]) -> bytes:
    """Inverse of :func:`_pb_fields`."""
    out = bytearray()
    for num, wt, raw in fields:
        out += _pb_varint(num << 3 | wt)
        out += (_pb_varint(len(raw)) + raw) if wt == 2 else raw
    return bytes(out)


#: The end-of-stream marker of the Arrow IPC stream format (continuation, length 0).
_IPC_EOS = b"\xff\xff\xff\xff\x00\x00\x00\x00"


def _sorted_schema_ipc(ipc: bytes) -> bytes:
    """An Arrow IPC schema (stream without batches) with its fields sorted by name: the
    schema message, then the end-of-stream marker (what a stream writer gives)."""
    schema = pa.ipc.read_schema(pa.py_buffer(ipc))
    if len(set(schema.names)) == len(schema.names):  # unique names: they alone order
        fields = sorted(schema, key=lambda f: f.name)
    else:
        fields = sorted(schema, key=lambda f: (f.name, str(f.type),
                                               sorted((f.metadata or {}).items())))
    return pa.schema(fields, metadata=schema.metadata).serialize().to_pybytes() + _IPC_EOS


def canonical_footer(data: bytes) -> bytes:
    """``data`` (a whole RRD file) with its footer in a canonical order.

    The footer (an ``RrdFooter`` protobuf: one ``RrdManifest`` per store, each with the
    store's Sorbet schema, the schema's SHA-256 and the chunk index) is the only part of
    the file the SDK lays out in hash-map order, seeded per process: the manifests come
    in any order and the schema's fields in any order (its SHA-256 is defined over the
    fields sorted by name, and the chunk index is already in a fixed order). Here the
    manifests are sorted by store id and each schema's fields by name; the End message's
    length and the stream footer (span, xxHash32 checksum) are rewritten to match. A file
    without a footer is returned unchanged.
    """
    tail = len(data) - 32
    if tail < 12 or data[tail + 20:tail + 28] != b"RRF2FOOT":
        return data
    foff = struct.unpack_from("<Q", data, tail)[0]
    if foff < 28:
        return data
    return data[:foff - 16] + _canonical_tail(data[foff - 16:], foff - 16)


def _canonical_tail(tail: bytes, at: int) -> bytes:
    """The End message (at byte ``at`` of the file), footer and stream footer ``tail`` of
    an RRD file, the footer in canonical order (:func:`canonical_footer`); unchanged when
    it is not such a tail."""
    if len(tail) < 48 or tail[-12:-4] != b"RRF2FOOT":
        return tail
    foff, flen = struct.unpack_from("<QQ", tail, len(tail) - 32)
    kind, n = struct.unpack_from("<QQ", tail, 0)
    if kind != 0 or n != flen or foff != at + 16 or 16 + flen + 32 != len(tail):
        return tail
    manifests = []
    for num, wt, raw in _pb_fields(tail[16:16 + flen]):
        fields = _pb_fields(raw) if (num, wt) == (1, 2) else []
        for k, (fnum, fwt, fraw) in enumerate(fields):
            if (fnum, fwt) == (2, 2):  # sorbet_schema: Schema { bytes arrow_schema = 1 }
                fields[k] = (2, 2, _pb_encode([(1, 2, _sorted_schema_ipc(v))
                                               if (m, w) == (1, 2) else (m, w, v)
                                               for m, w, v in _pb_fields(fraw)]))
        store = next((v for m, w, v in fields if (m, w) == (1, 2)), b"")
        manifests.append((store, num, wt, _pb_encode(fields) if fields else raw))
    footer = _pb_encode([(num, wt, raw) for _, num, wt, raw in sorted(manifests)])
    return (struct.pack("<QQ", 0, len(footer)) + footer
            + struct.pack("<QQI", foff, len(footer), xxh32_fast(footer, RRD_FOOTER_SEED))
            + tail[-12:])


def _log_properties(rec: Any, name: str, t0_ns: int) -> None:
    """The recording's name and start time (what ``send_recording_name`` and
    ``send_recording_start_time_nanos`` send), as static rows of ``/__properties``."""
    info = rr.archetypes.RecordingInfo  # its from_fields(name=…), from_fields(start_time=…)
    rec.log("/__properties", _Row([_Col(info.descriptor_name(), pa.array([name], pa.string()))]),
            static=True)
    rec.log("/__properties", _Row([_Col(info.descriptor_start_time(),
                                        pa.array([int(t0_ns)], pa.int64()))]), static=True)


def log_trace(log: ChunkLog, trace: ReplayTrace, frames: Iterable[RgbdFrame] | None,
              sim_color: Sequence[int] | None = None, arm: str | None = None,
              properties: bool = True) -> None:
    """Log ``trace`` (and the camera ``frames``, consumed once) into ``log``.

    ``sim_color`` recolours the flown UAV and, with ``arm``, the time series, named
    ``arm: …`` (arms side by side); ``properties`` adds the recording's name and start
    time first (a single recording)."""
    if properties:
        _log_properties(log, recording_name(trace), int(trace.t0_ns))
    _log_trace(log, trace, frames, sim_color=sim_color, arm=arm)  # type: ignore[arg-type]


def raw_chunks(trace: ReplayTrace, frames: Iterable[RgbdFrame] | None, tmp: Path,
               sim_color: Sequence[int] | None = None, arm: str | None = None) -> list[Any]:
    """The reference path: ``trace`` logged through the SDK's own
    :class:`rerun.RecordingStream` into a scratch file ``tmp``, its chunks read back (file
    removed) and renumbered from the trial's t0 (:func:`_renumbered`).

    :func:`log_trace` builds the same chunks directly (the tests compare the two); this
    one stays as the check that the direct chunks are what the SDK would log.
    """
    from rerun.chunk import RrdReader

    rec = rr.RecordingStream(APPLICATION_ID, recording_id="scratch", send_properties=False,
                             batcher_config=_batcher())
    rec.set_log_time_enabled(False)  # wall-clock time of writing is noise here
    rec.save(tmp)
    try:
        rec.send_recording_name(recording_name(trace))
        rec.send_recording_start_time_nanos(int(trace.t0_ns))
        _log_trace(rec, trace, frames, sim_color=sim_color, arm=arm)
        rec.flush()
    except BaseException:
        rec.disconnect()
        tmp.unlink(missing_ok=True)
        raise
    rec.disconnect()
    try:
        return _renumbered(list(RrdReader(tmp).stream()), int(trace.t0_ns))
    finally:
        tmp.unlink(missing_ok=True)


def write_chunks(chunks: Sequence[Any], path: Path, blueprint: rrb.Blueprint | Sequence[Any],
                 recording_id: str | None = None) -> Path:
    """Write ``chunks`` (in order, ids as given) as one recording with ``blueprint`` (a
    Blueprint, or its chunks from :func:`blueprint_chunks`) to ``path`` (via ``.part``).

    With a ``recording_id`` the stream is reproducible (module doc): the chunks come with
    deterministic ids (a :class:`ChunkLog`), the blueprint's are numbered from
    :data:`BLUEPRINT_BASE`, and the store-info stamps, the blueprint's store id and the
    footer's order are fixed in place.
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    deterministic = recording_id is not None
    rid = recording_id if deterministic else str(uuid.uuid4())
    try:
        storage = _blueprint_storage(blueprint)
        out = rr.RecordingStream(APPLICATION_ID, recording_id=rid, send_properties=False,
                                 batcher_config=_batcher())
        rr.bindings.save(path=str(tmp), default_blueprint=storage,  # type: ignore[attr-defined]
                         recording=out.to_native(), write_footer=True)
        out.send_chunks(list(chunks))  # one call, pushed to the batcher in order
        out.flush()
        out.disconnect()
        if deterministic:
            _scrub_file(tmp, hashlib.sha256(rid.encode()).hexdigest())
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)
    return path


def write_rrd(trace: ReplayTrace, frames: Iterable[RgbdFrame] | None, path: Path,
              recording_id: str | None = None) -> Path:
    """Write ``trace`` (and the camera ``frames``, consumed once, if given) to ``path``.

    The chunks are built directly (:func:`log_trace` into a :class:`ChunkLog`, no scratch
    file, no viewer, no global state) and written by a :class:`rerun.RecordingStream`
    saved with :func:`default_blueprint`; ``recording_id`` makes the id deterministic
    (else random), and with it every byte: row and chunk ids count from the trial's t0,
    no wall-clock timestamp is logged, and the footer is put in canonical order. The file
    is written as ``path + '.part'``, flushed and disconnected (footer written) and then
    renamed. Returns ``path``.
    """
    path = Path(path)
    base = int(trace.t0_ns) if recording_id is not None else time.time_ns()
    log = ChunkLog(base)
    log_trace(log, trace, frames)
    return write_chunks(log.chunks(), path, blueprint_chunks(eye=side_eye(trace)),
                        recording_id)
