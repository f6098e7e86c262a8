"""Render a run directory's report.html to a PNG with headless Chromium, to look at the page.

Usage::

    python benchmarks/render_report.py RUN_DIR [--out PNG] [--width 1200] [--height 1600]
                                       [--no-write]

Writes (or, with ``--no-write``, reuses) ``RUN_DIR/report.html`` via
:func:`wifislam.workflow.report.write_report`, then takes a screenshot of it with
``chromium --headless`` (networking off, a throw-away profile). The default output is
``RUN_DIR/report.png``, a name the report never embeds. Exits 0 with a message, without a
screenshot, when no Chromium is installed (``apt-get install -y chromium`` on Debian).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

_BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def find_browser() -> str | None:
    for name in _BROWSERS:
        path = shutil.which(name)
        if path:
            return path
    return None


def screenshot(html_path: Path, png_path: Path, width: int, height: int, browser: str,
               timeout: float = 120.0) -> None:
    png_path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="wifislam-chromium-") as profile:
        cmd = [
            browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
            "--no-first-run", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--hide-scrollbars", f"--user-data-dir={profile}",
            f"--screenshot={png_path}", f"--window-size={width},{height}",
            html_path.resolve().as_uri(),
        ]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0 or not png_path.is_file():
        sys.stderr.write(proc.stderr[-2000:])
        raise SystemExit(f"chromium failed (exit {proc.returncode}); no screenshot written")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", type=Path, help="run directory (with model.json)")
    ap.add_argument("--out", type=Path, default=None, help="PNG path (default RUN_DIR/report.png)")
    ap.add_argument("--width", type=int, default=1200)
    ap.add_argument("--height", type=int, default=1600)
    ap.add_argument("--no-write", action="store_true",
                    help="render the existing report.html instead of writing it first")
    args = ap.parse_args(argv)

    html_path = args.run_dir / "report.html"
    if not args.no_write:
        from wifislam.errors import WifiSlamError
        from wifislam.workflow.report import write_report

        try:
            html_path = write_report(args.run_dir)
        except WifiSlamError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(f"wrote {html_path}")
    elif not html_path.is_file():
        print(f"error: {html_path} does not exist", file=sys.stderr)
        return 2

    browser = find_browser()
    if browser is None:
        print("skipped: no chromium found (install it with `apt-get install -y chromium`)")
        return 0
    out = args.out or args.run_dir / "report.png"
    screenshot(html_path, out, args.width, args.height, browser)
    print(f"screenshot {out} ({args.width}x{args.height}, {browser})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
