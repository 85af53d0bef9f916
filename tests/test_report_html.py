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
from dodgelab.report.html import (
    Code,
    FigureBlock,
    Heading,
    LinkRow,
    LinksBlock,
    TableBlock,
    render_html,
    render_markdown,
)
from dodgelab.report.tables import Table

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
    refs = re.findall(r'src="([^"]+)"', html)
    assert refs and all(r.startswith("data:") for r in refs), refs
    # links only to the run files beside the report, never out of its folder or the machine
    assert all(not re.match(r"(/|\.\.|[a-z]+:)", h) for h in re.findall(r'href="([^"]+)"', html))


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


_CHECK = """<script>
window.addEventListener('load', () => {
  const W = document.documentElement.clientWidth;
  const imgs = [...document.images].map(i => [i.complete && i.naturalWidth > 0,
                                               i.getBoundingClientRect().width]);
  const tables = [...document.querySelectorAll('table')].map(t => {
    const r = t.getBoundingClientRect(), p = t.parentElement.getBoundingClientRect();
    return [r.right <= p.right + 0.5 && t.scrollWidth <= t.clientWidth + 1, r.right];});
  const out = document.createElement('pre');
  out.id = 'dodgelab-check';
  out.textContent = JSON.stringify({W, scroll: document.documentElement.scrollWidth,
                                    imgs, tables});
  document.body.appendChild(out);
});
</script>"""


def dom_check(page: Path, tmp: Path) -> dict:
    """Load ``page`` in headless Chromium (1200 px wide) and return, from the DOM after
    the load event, each image (loaded and decoded, drawn width), each table (inside its
    parent, nothing scrolled) and the page's widths."""
    import html as _html
    import json

    probe = tmp / ("probe-" + page.name)
    probe.write_text(page.read_text().replace("</body>", _CHECK + "</body>"))
    with tempfile.TemporaryDirectory() as profile:
        r = subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
                            "--no-first-run", "--disable-background-networking",
                            "--disable-component-update", "--disable-sync",
                            f"--user-data-dir={profile}", "--window-size=1200,3000",
                            "--virtual-time-budget=5000", "--dump-dom", probe.resolve().as_uri()],
                           capture_output=True, text=True, timeout=120, check=False)
    m = re.search(r'<pre id="dodgelab-check">(.*?)</pre>', r.stdout, re.S)
    assert m, r.stderr[-2000:]
    return json.loads(_html.unescape(m.group(1)))


def _links_page() -> list:
    long = "/very/long/folder/" + "nested-" * 12 + "out"
    rows = [LinkRow(f"smoke-{i:04d}", [(f"{a} result.json", f"runs/{a}/smoke-{i:04d}/result.json")
                                       for a in ("uad", "uad-notemporal")]
                    + [("uad replay.rrd", f"runs/uad/smoke-{i:04d}/replay.rrd")],
                    f"dodgelab view {long}/runs/uad/smoke-{i:04d} "
                    f"{long}/runs/uad-notemporal/smoke-{i:04d} --out smoke-{i:04d}-side.rrd")
            for i in range(3)]
    return [Heading("Trials"), LinksBlock(rows, "Per trial")]


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed "
                    "(apt-get install -y chromium)")
def test_every_figure_loads_and_no_table_overflows(small_report, tmp_path):
    page = small_report / "report.html"
    links = tmp_path / "links.html"
    links.write_text(render_html(_links_page(), "links"))
    for p in (page, links):
        res = dom_check(p, tmp_path)
        assert res["scroll"] <= res["W"], res  # no horizontal scrolling of the page
        assert all(ok for ok, _ in res["tables"]), res["tables"]
        assert all(ok and w > 100 for ok, w in res["imgs"]), res["imgs"]
    assert len(dom_check(page, tmp_path)["imgs"]) == 3


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed "
                    "(apt-get install -y chromium)")
def test_the_browser_check_catches_a_broken_figure_and_a_wide_table(tmp_path):
    """Controls: an undecodable figure and a table of unbreakable cells fail the check."""
    wide = Table(headers=["x" * 30] + [f"c{i}" for i in range(14)],
                 rows=[["y" * 60] + ["1234567890.123"] * 14], title="too wide")
    page = tmp_path / "bad.html"
    page.write_text(render_html([FigureBlock("broken.png", "broken", b"not a png"),
                                 TableBlock(wide), Code("x")], "bad"))
    res = dom_check(page, tmp_path)
    assert [ok for ok, _ in res["imgs"]] == [False]
    assert not all(ok for ok, _ in res["tables"]) and res["scroll"] > res["W"]


def test_links_in_markdown_and_html():
    blocks = _links_page()
    md = render_markdown(blocks)
    assert "- **smoke-0000**: [uad result.json](runs/uad/smoke-0000/result.json) · " in md
    assert "`dodgelab view /very/long" in md
    h = render_html(blocks, "t")
    assert '<a href="runs/uad-notemporal/smoke-0002/result.json">' in h
    assert h.count("<code>dodgelab view") == 3
