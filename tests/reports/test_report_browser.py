"""report.html in a real browser (headless Chromium, Debian's `chromium`; .ci/run installs it): every
image loads, no console error, no network request, the findings on the first screen."""

import os
import struct

import pytest

from piezostage.reports._browser import check_page, find_chromium

#: the first screen: the viewport the test sets (CSS pixels)
WIDTH, HEIGHT = 1280, 1200


@pytest.fixture(scope="module")
def chromium():
    path = find_chromium()
    if path is None:
        if os.environ.get("CI"):
            pytest.fail("Chromium is missing on CI: .ci/run must install Debian's 'chromium' package")
        pytest.skip("no Chromium on PATH (apt-get install chromium)")
    return path


def _png_size(data: bytes) -> tuple:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def test_quick_report_in_chromium(quick_study, chromium, tmp_path):
    html = quick_study["out"] / "report.html"
    page = check_page(html, width=WIDTH, height=HEIGHT, binary=chromium,
                      selectors=("#summary", "#comparison table", "#comparison .table-wrap", "#fig-comparison img",
                                 "#provenance"))
    n_img = html.read_text(encoding="utf-8").count("<img ")
    assert page.images == n_img >= 16
    assert page.broken_images == [] and page.missing_alt == 0
    assert page.console_errors == []
    assert page.requests == [], "the page is not self-contained"
    summary = page.boxes["#summary"]
    assert summary is not None and 0 <= summary["top"] < summary["bottom"] <= HEIGHT, summary
    # the headline comparison (table and figure) starts on the first screen too, side by side, the figure wide
    # enough to read (its labels are 8 pt at 4.6 in: legible from about a third of the page) and the table whole
    for sel in ("#comparison table", "#fig-comparison img"):
        assert page.boxes[sel] is not None and page.boxes[sel]["top"] < HEIGHT, (sel, page.boxes[sel])
    table, fig = page.boxes["#comparison .table-wrap"], page.boxes["#fig-comparison img"]
    assert fig["width"] >= WIDTH / 3, fig
    assert table["right"] <= fig["left"] and not table["overflow"], (table, fig)
    assert page.boxes["#provenance"]["top"] > page.height * 0.8  # at the bottom
    assert _png_size(page.screenshot) == (WIDTH, HEIGHT)
    (tmp_path / "first-screen.png").write_bytes(page.screenshot)


def test_the_check_sees_what_a_broken_page_does(chromium, tmp_path):
    """the same check on a page that is broken in every way it looks for"""
    page = tmp_path / "broken.html"
    page.write_text("<!DOCTYPE html><html><head><meta charset='utf-8'><title>b</title></head><body>"
                    f"<div style='height:{HEIGHT + 300}px'></div><div id='summary'>late</div>"
                    "<img src='data:image/png;base64,AAAA' alt='not a png'><img src='http://127.0.0.1:9/x.png'>"
                    "<div id='wide' style='width:300px;overflow-x:auto'><div style='width:900px'>x</div></div>"
                    "<script>console.error('boom')</script></body></html>", encoding="utf-8")
    c = check_page(page, width=WIDTH, height=HEIGHT, binary=chromium, selectors=("#summary", "#absent", "#wide"))
    assert c.images == 2 and len(c.broken_images) == 2 and c.missing_alt == 1
    assert any("boom" in e for e in c.console_errors)
    assert c.requests == ["http://127.0.0.1:9/x.png"]
    assert c.boxes["#summary"]["top"] > HEIGHT and c.boxes["#absent"] is None
    assert c.boxes["#wide"]["width"] == 300 and c.boxes["#wide"]["overflow"]
