"""The study report as a reader gets it: page size (self-contained, target under about 5 MB for the
full study), figure sizes, and what headless Chromium sees (broken images, console errors,
network requests, where the findings sit on a 1280 x 1200 first screen).

    python benchmarks/bench_report.py                 # the full study (a few minutes)
    python benchmarks/bench_report.py --quick         # reproduce --quick
    python benchmarks/bench_report.py --folder DIR    # an existing results folder
    python benchmarks/bench_report.py --quick --screenshot docs/figures/report-first-screen.png
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from piezostage.experiments.config import load_config
from piezostage.experiments.runner import run_study
from piezostage.reports._browser import check_page, find_chromium

WIDTH, HEIGHT = 1280, 1200


def _small_png(png: bytes) -> bytes:
    """the screenshot in 128 colours (a page of text and flat plots: no visible change, about a third of the
    bytes), for the README; Pillow comes with matplotlib"""
    import io

    from PIL import Image

    out = io.BytesIO()
    Image.open(io.BytesIO(png)).convert("RGB").quantize(colors=128, method=Image.Quantize.MEDIANCUT,
                                                        dither=Image.Dither.NONE).save(out, "PNG", optimize=True)
    return out.getvalue()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the --quick study instead of the full one")
    ap.add_argument("--folder", type=Path, help="measure this results folder (no run)")
    ap.add_argument("--screenshot", type=Path, help="write the first screen (PNG) here")
    args = ap.parse_args()

    tmp = None
    if args.folder is None:
        tmp = tempfile.TemporaryDirectory(prefix="bench-report-")
        folder = Path(tmp.name)
        cfg = load_config()
        cfg = cfg.for_quick() if args.quick else cfg
        t0 = time.perf_counter()
        run_study(cfg, folder)
        print(f"study ({'quick' if args.quick else 'full'}): {time.perf_counter() - t0:.1f} s")
    else:
        folder = args.folder
    html = folder / "report.html"
    figs = sorted(folder.glob("*.svg")) + sorted(folder.glob("*.png"))
    print(f"report.html: {html.stat().st_size / 1e6:.2f} MB (target < 5 MB); report.md: "
          f"{(folder / 'report.md').stat().st_size / 1e3:.1f} kB")
    print(f"figures: {len(figs)}, {sum(f.stat().st_size for f in figs) / 1e6:.2f} MB on disk, largest "
          + ", ".join(f"{f.name} {f.stat().st_size / 1e3:.0f} kB"
                      for f in sorted(figs, key=lambda f: -f.stat().st_size)[:3]))
    if find_chromium() is None:
        print("Chromium: not installed (apt-get install chromium); browser check skipped")
    else:
        t0 = time.perf_counter()
        page = check_page(html, width=WIDTH, height=HEIGHT, selectors=("#summary", "#comparison table",
                                                                      "#fig-comparison img"))
        s = page.boxes["#summary"]
        print(f"Chromium ({time.perf_counter() - t0:.1f} s): {page.images} images, {len(page.broken_images)} broken, "
              f"{page.missing_alt} without alt text, {len(page.console_errors)} console errors, "
              f"{len(page.requests)} network requests; page {page.height} px tall")
        print(f"first screen {WIDTH} x {HEIGHT}: findings at {s['top']:.0f}-{s['bottom']:.0f} px, comparison table "
              f"from {page.boxes['#comparison table']['top']:.0f} px, figure from "
              f"{page.boxes['#fig-comparison img']['top']:.0f} px")
        if args.screenshot:
            args.screenshot.parent.mkdir(parents=True, exist_ok=True)
            args.screenshot.write_bytes(_small_png(page.screenshot))
            print(f"screenshot: {args.screenshot} ({args.screenshot.stat().st_size / 1e3:.0f} kB)")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
