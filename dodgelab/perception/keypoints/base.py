"""The keypoint-source interface, and the onnxruntime session helper the ONNX sources share.

A keypoint source turns one :class:`~dodgelab.types.RgbdFrame` into the 2D COCO-17
keypoints of every person in it. It is stateful (it may track people across frames),
so a run calls :meth:`KeypointSource.reset` before each recording.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

from dodgelab.errors import InputNotFoundError, UsageError
from dodgelab.types import Keypoints2D, RgbdFrame

DEFAULT_PROVIDERS: tuple[str, ...] = ("CPUExecutionProvider",)


class KeypointSource(ABC):
    """Frames in, 2D keypoints out.

    ``__call__(frame)`` returns the :class:`Keypoints2D` seen in ``frame`` (stamped with
    ``frame.stamp_ns``), or ``None`` when nobody was detected in this frame. Plugins may
    subclass this or just provide ``name``, ``__call__`` and ``reset`` (duck typing).
    """

    #: The registry name of the source (``recorded``, ``rtmpose``, ...).
    name: ClassVar[str] = ""

    @abstractmethod
    def __call__(self, frame: RgbdFrame) -> Keypoints2D | None:
        """Keypoints of every person in ``frame``, or ``None`` for no detection."""

    def reset(self) -> None:  # noqa: B027 - deliberately a no-op default
        """Forget all state carried between frames (tracks, previous boxes)."""


def is_keypoint_source(obj: object) -> bool:
    """True when ``obj`` has the :class:`KeypointSource` shape (name, __call__, reset)."""
    return (isinstance(getattr(obj, "name", None), str) and callable(obj)
            and callable(getattr(obj, "reset", None)))


def open_onnx_session(path: str | Path, what: str, *,
                      providers: Sequence[str] | None = None,
                      intra_op_threads: int = 1) -> Any:
    """Open ``path`` as an onnxruntime ``InferenceSession``, with one-line errors.

    ``what`` names the model in messages ("pose model", "detector model").
    ``intra_op_threads=1`` (with one inter-op thread and sequential execution) makes
    results independent of the machine's core count; 0 lets onnxruntime choose.
    Raises :class:`InputNotFoundError` for a missing file and :class:`UsageError` for
    a file onnxruntime cannot load or an unavailable execution provider.
    """
    import onnxruntime as ort

    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(f"{what} not found: {path} (pass an existing .onnx file)")
    providers = list(providers or DEFAULT_PROVIDERS)
    available = ort.get_available_providers()
    missing = [p for p in providers if p not in available]
    if missing:
        raise UsageError(f"onnxruntime execution provider(s) {', '.join(missing)} not "
                         f"available; available: {', '.join(available)}")
    if intra_op_threads < 0:
        raise UsageError(f"intra_op_threads must be >= 0, got {intra_op_threads}")
    so = ort.SessionOptions()
    so.intra_op_num_threads = int(intra_op_threads)
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.log_severity_level = 3  # errors only: keep the CLI output clean
    try:
        return ort.InferenceSession(str(path), sess_options=so, providers=providers)
    except Exception as e:  # onnxruntime raises several unrelated types for bad files
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise UsageError(f"cannot load {what} {path} as ONNX: {first[:200]}") from e


def describe_io(args: Sequence[Any]) -> str:
    """``name[1,3,256,192]`` list of onnxruntime NodeArgs, for error messages."""
    return ", ".join(f"{a.name}[{','.join(str(d) for d in a.shape)}]" for a in args) or "none"
