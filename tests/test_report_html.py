"""report.html is self-contained and shows its figures in headless Chromium."""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest
from reportfake import fake_results

from dodgelab.report.ablation import build_report

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def screenshot(html: Path, png: Path, height: int = 4000) -> np.ndarray:
    """Render ``html`` with headless Chromium; returns the RGB pixels (floats 0..1)."""
    from matplotlib.image import imread

    with tempfile.TemporaryDirectory() as profile:
        subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
                        "--disable-quic", "--no-first-run", "--disable-background-networking",
                        "--disable-component-update", "--disable-sync",
                        f"--user-data-dir={profile}", f"--screenshot={png}",
                        f"--window-size=1200,{height}", html.resolve().as_uri()],
                       capture_output=True, timeout=120, check=False)
    assert png.is_file(), "chromium wrote no screenshot"
    return imread(png)[..., :3]


def figure_bands(img: np.ndarray, min_rows: int = 150) -> list[tuple[int, int]]:
    """Vertical bands where a figure is drawn: rows with a wide run of pure white.

    The page background is off-white and table cells are tinted, so only the PNG
    figures (white canvas) put hundreds of pure-white pixels on a row.
    """
    white = (img > 0.999).all(axis=2)
    rows = np.append(white.sum(axis=1) > 300, False)
    bands, start = [], None
    for y, on in enumerate(rows):
        if on and start is None:
            start = y
        elif not on and start is not None:
            bands.append((start, y))
            start = None
    # a figure's plot area may interrupt the white on a few rows: merge gaps < 12 px
    merged: list[list[int]] = []
    for a, b in bands:
        if merged and a - merged[-1][1] < 12:
            merged[-1][1] = b
        else:
            merged.append([a, b])
    return [(a, b) for a, b in merged if b - a >= min_rows]


@pytest.fixture(scope="module")
def small_report(tmp_path_factory) -> Path:
    keep = {f"grid-{i:04d}" for i in range(6)}
    res = [r for r in fake_results() if r["trial"] in keep]
    out = tmp_path_factory.mktemp("html")
    build_report(res, out, "dodgelab report ablation x", ["uad", "uad-notemporal"], None)
    return out


def test_html_is_self_contained(small_report):
    html = (small_report / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 3
    refs = re.findall(r'(?:src|href)="([^"]+)"', html)
    assert refs and all(r.startswith("data:") for r in refs), refs


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed "
                    "(apt-get install -y chromium)")
def test_figures_visible_in_headless_chromium(small_report, tmp_path):
    img = screenshot(small_report / "report.html", tmp_path / "shot.png")
    assert img.shape[1] == 1200
    bands = figure_bands(img)
    # success rate, d_min, timeline: three tall coloured regions, stacked down the page
    assert len(bands) >= 3, bands
    for a, b in bands[:3]:
        region = img[a:b]
        coloured = region.max(axis=2) - region.min(axis=2) > 0.25  # bars, points, lanes
        dark = region.max(axis=2) < 0.3  # axes and text
        assert coloured.mean() > 0.002 and dark.mean() > 0.002, (a, b)
    # the control: the same page without its images has no coloured region at all
    bare = (small_report / "report.html").read_text()
    bare = re.sub(r'src="data:image/png;base64,[^"]+"', 'src=""', bare)
    (tmp_path / "bare.html").write_text(bare)
    assert figure_bands(screenshot(tmp_path / "bare.html", tmp_path / "bare.png")) == []
    shutil.copy(tmp_path / "shot.png", Path(tempfile.gettempdir()) / "dodgelab-report-shot.png")
