"""Timings and results of `treegen certify` on the LQR law, the default tree and an affine-leaf tree.

    python bench/bench_certify.py [--spec verify/certify-default.toml] [--json out.json] [--tree LABEL=PATH ...]

One row per controller and certificate: verdict, seconds, the set's size, the disturbance bound, falsification.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from treegen.certify import CertifyConfig, run_certify  # noqa: E402

CONTROLLERS = [("LQR law", None), ("default tree (generated/tree.json)", ROOT / "generated" / "tree.json"),
               ("affine-leaf tree (tests/data/certify/affine-lqr.json)", ROOT / "tests/data/certify/affine-lqr.json")]


def size(c: dict) -> str:
    s = c["set"]
    if s.get("kind") == "ellipsoid":
        e = s["extent"]
        return (f"r={s['r']:.3g}: theta [{e['theta'][0]:.3f}, {e['theta'][1]:.3f}], "
                f"theta_dot [{e['theta_dot'][0]:.3f}, {e['theta_dot'][1]:.3f}]")
    r = c["reach"]
    th = max(abs(v) for v in sum(r["theta_bounds"], [])) if r["theta_bounds"] else 0.0
    return f"{r['steps_done']}/{c['steps']} steps, |theta| <= {th:.4f}, sets/step <= {max(r['sets_per_step'] or [0])}"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--spec", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--tree", action="append", default=[], metavar="LABEL=PATH", help="another tree to certify")
    a = ap.parse_args()
    extra = [(t.split("=", 1)[0], Path(t.split("=", 1)[1])) for t in a.tree]
    rows = []
    for label, tree in CONTROLLERS + extra:
        t0, c0 = time.perf_counter(), time.process_time()
        report = run_certify(CertifyConfig(spec=a.spec, tree=tree), emit=lambda s: None)
        total, cpu = time.perf_counter() - t0, time.process_time() - c0
        for c in report["certificates"]:
            f = c["falsification"] or {}
            rows.append({"controller": label, "certificate": c["name"], "verdict": c["verdict"],
                         "certified": c["certified"], "seconds": round(c["seconds"], 2),
                         "cpu": round(c["cpu_seconds"], 2), "set": size(c),
                         "contains_reset_box": c["contains_reset_box"],
                         "falsification": f"{f.get('evaluations', 0)} runs, worst {f.get('worst_case', {}).get('score', 0):.3g}, "
                                          f"{f.get('failures', 0)} failures"})
        rows.append({"controller": label, "certificate": "(total, incl. linearisation)", "seconds": round(total, 2), "cpu": round(cpu, 2)})
    print("| controller | certificate | verdict | wall s | CPU s | set | holds reset box | falsification (MuJoCo) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['controller']} | {r['certificate']} | {r.get('verdict', '')} | {r['seconds']} | {r['cpu']} | {r.get('set', '')} | "
              f"{r.get('contains_reset_box', '')} | {r.get('falsification', '')} |")
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
