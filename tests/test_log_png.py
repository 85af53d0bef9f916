"""The ISA-L PNG writer against libpng's decoder (OpenCV) and against the libpng writer."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from dodgelab.config import SynthConfig
from dodgelab.errors import ConfigError
from dodgelab.log import open_recording
from dodgelab.log.png import encode_png16
from dodgelab.synth.record import synth_trial
from dodgelab.synth.scenario import Scenario


def _decode(png: bytes) -> np.ndarray:
    out = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
    assert out is not None
    return out


def _images() -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:480, 0:640]
    terraced = (1000 + 8 * np.round(3000 / (1 + 0.01 * yy + 0.002 * xx) / 8)).astype(np.uint16)
    terraced[100:180, 200:260] = 0  # a hole
    return [rng.integers(0, 65536, (37, 23), dtype=np.uint16),  # every byte value
            np.zeros((5, 7), np.uint16), np.full((1, 1), 65535, np.uint16),
            rng.integers(0, 9000, (1, 640), dtype=np.uint16),
            rng.integers(0, 9000, (480, 1), dtype=np.uint16), terraced]


@pytest.mark.parametrize("level", [0, 1, 2, 3])
def test_png16_decodes_to_the_same_pixels(level: int) -> None:
    for img in _images():
        out = _decode(encode_png16(img, level))
        assert out.dtype == np.uint16 and out.shape == img.shape
        assert np.array_equal(out, img)


def test_png16_rejects_what_it_cannot_write() -> None:
    for bad in (np.zeros((4, 4), np.float32), np.zeros((4, 4, 3), np.uint16),
                np.zeros((0, 4), np.uint16)):
        with pytest.raises(ValueError):
            encode_png16(bad)


def test_isal_and_libpng_depth_decode_identically(tmp_path: Path) -> None:
    """The two compressedDepth encoders of a synthetic trial give the same depth frames."""
    scn = Scenario(trial_id="png", index=3, seed=2, kind="hover", duration_s=0.4, distance_m=4.0)
    depth = {}
    for deflate in ("isal", "zlib"):
        cfg = SynthConfig()
        cfg.png_deflate = deflate
        p = tmp_path / f"{deflate}.mcap"
        synth_trial(scn, p, cfg=cfg)
        depth[deflate] = [f.depth_m for f in open_recording(p).iter_frames()]
    assert len(depth["isal"]) == 12
    for a, b in zip(depth["isal"], depth["zlib"], strict=True):
        assert np.array_equal(a, b) and (a > 0).mean() > 0.5
    cfg = SynthConfig()
    cfg.png_deflate = "lzma"
    with pytest.raises(ConfigError, match="png_deflate"):
        synth_trial(scn, tmp_path / "x.mcap", cfg=cfg)
