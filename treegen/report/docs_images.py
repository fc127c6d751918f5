"""The README's pictures: a report's main figures copied, and a screenshot of its dashboard taken in Chromium.

    python -m treegen.report.docs_images out/report --out docs/img [--frame N]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from treegen.errors import TreegenError
from treegen.report import MANIFEST, REPORT_FORMAT
from treegen.report.browser import Browser, file_url
from treegen.tree import atomic_write

FIGURES = ("fidelity", "steady_state", "control_effort", "decision_boundary", "tree_diagram", "learning_curve")
SCREEN = (1400, 1000)
DEFAULT_FRAME_S = 10.0  # s: well past the transient, on the limit cycle


def write_docs_images(report_dir: Path, out_dir: Path, frame: int | None = None) -> list[Path]:
    """Copy the figures and screenshot the dashboard at `frame` (default: 10 s in, or the last frame)."""
    try:
        manifest = json.loads((report_dir / MANIFEST).read_text())
    except (OSError, ValueError):
        manifest = {}
    if manifest.get("format") != REPORT_FORMAT:
        raise TreegenError(f"{report_dir}: not a treegen report folder (no {MANIFEST}); run treegen report first")
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name in FIGURES:
        if name in manifest["figures"]:
            atomic_write(out_dir / f"{name}.png", (report_dir / f"{name}.png").read_bytes())
            written.append(out_dir / f"{name}.png")
    with Browser(width=SCREEN[0], height=SCREEN[1]) as b:
        b.open(file_url(report_dir / "dashboard.html"))
        count, dt = b.evaluate("[window.treegenDashboard.frameCount, JSON.parse("
                               "document.getElementById('treegen-data').textContent).dt]")
        k = min(count - 1, round(DEFAULT_FRAME_S / dt)) if frame is None else frame
        b.evaluate(f"window.treegenDashboard.setFrame({int(k)})")
        height = b.evaluate("document.documentElement.scrollHeight")
        b.send("Emulation.setDeviceMetricsOverride",
               {"width": SCREEN[0], "height": int(height), "deviceScaleFactor": 1, "mobile": False})
        b.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
        if b.console:
            raise TreegenError(f"the dashboard logged {b.console[0]['level']}: {b.console[0]['text']}")
        shot = out_dir / "dashboard.png"
        b.screenshot(shot)
        written.append(shot)
    return written


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m treegen.report.docs_images", description=__doc__.splitlines()[0])
    p.add_argument("report", type=Path, help="a folder written by treegen report")
    p.add_argument("--out", type=Path, default=Path("docs/img"))
    p.add_argument("--frame", type=int, default=None, help="the dashboard frame to show (default: 10 s in)")
    a = p.parse_args(argv)
    try:
        for path in write_docs_images(a.report, a.out, a.frame):
            print(path)
    except TreegenError as e:
        print(f"treegen: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
