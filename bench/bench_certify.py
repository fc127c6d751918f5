"""Timings and results of `treegen certify` on the LQR law, the default tree and an affine-leaf tree, and (with
--plants) of the required plant certificates (verify/certify-{generated,mountaincar,pendulum,cartpole,idp}.toml),
each beside its ARCH-COMP AINNCS anchor and that anchor's published time where one was found.

    python bench/bench_certify.py [--spec verify/certify-riccati.toml] [--json out.json] [--tree LABEL=PATH ...]
    OMP_NUM_THREADS=1 python bench/bench_certify.py --plants [--only MountainCar ...] [--json out.json]

One row per controller and certificate: verdict, seconds, the set's size, the disturbance bound, falsification.
With --plants the work column counts what each certificate's budget counts: box-steps, zonotope-steps, cells of an
invariant set (cell pieces of a sliding set), or cell images (`sets = "cells"`, CartPole's balance-cells-5).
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
    if "reach" not in c:
        return s.get("kind", "none")
    r = c["reach"]
    th = max(abs(v) for v in sum(r["theta_bounds"], [])) if r["theta_bounds"] else 0.0
    return f"{r['steps_done']}/{c['steps']} steps, |theta| <= {th:.4f}, sets/step <= {max(r['sets_per_step'] or [0])}"


PLANT_SPECS = [("InvertedPendulum-v5 (MuJoCo, the shipped default tree)", "verify/certify-generated.toml",
                "generated/tree.json"),
               ("MountainCarContinuous-v0", "verify/certify-mountaincar.toml", "verify/trees/mountain_car.json"),
               ("Pendulum-v1", "verify/certify-pendulum.toml", "verify/trees/pendulum.json"),
               ("CartPole-v1", "verify/certify-cartpole.toml", "verify/trees/cartpole.json"),
               ("InvertedDoublePendulum-v5 (MuJoCo linearisation, sampled W, not proved)", "verify/certify-idp.toml",
                "treegen/data/teachers/InvertedDoublePendulum-v5/law.json")]
# The anchors beside each plant: ARCH-COMP's AINNCS benchmark of the same kind, its published time, and the source.
# Searched (the `search` tool, corpora pages, docs and code: "ARCH-COMP AINNCS single pendulum mountain car results
# time", "... results table runtime", "... results.csv"): the pages found hold the category reports' abstracts and the
# benchmarks' definitions, not their result tables, so no per-benchmark time is quoted (None); the tables are in the
# category reports named here.
REPORTS = ("ARCH-COMP23 AINNCS category report (CORA, JuliaReach, NNV on shared hardware; EPiC vol 96, pp. 89-125): "
           "https://portal.fis.tum.de/en/publications/arch-comp23-category-report-artificial-intelligence-and-neural-ne; "
           "ARCH-COMP26 AINNCS category report (CORA, CROWN-Reach, immrax, JuliaReach; 12 benchmarks; EPiC vol 110, "
           "pp. 85-130): https://easychair.org/publications/paper/GsKW")
ANCHORS = {
    "InvertedPendulum-v5": ("AINNCS CartPole (ARCH-COMP 2024): 4 states, controller step 0.02 s, upright by 8 s, "
                            "held 2 s", None, "https://github.com/verivital/ARCH-COMP2024/tree/main/benchmarks/CartPole"),
    "MountainCarContinuous-v0": ("no mountain-car benchmark in the AINNCS lists found (2022, 2024 benchmark tables)",
                                 None, "https://github.com/verivital/ARCH-COMP2024"),
    "Pendulum-v1": ("AINNCS Single Pendulum: theta in [1, 1.2], theta_dot in [0, 0.2], period 0.05, a 2x25 ReLU "
                    "network", None, "https://github.com/verivital/ARCH-COMP2024 (Single Pendulum, reach); "
                    "JuliaReach's InvertedPendulum example (ClosedLoopReachability.jl)"),
    "CartPole-v1": ("AINNCS CartPole (ARCH-COMP 2024)", None,
                    "https://github.com/verivital/ARCH-COMP2024/tree/main/benchmarks/CartPole"),
    "InvertedDoublePendulum-v5": ("AINNCS Double Pendulum (less-robust, more-robust; ARCH-COMP 2024)", None,
                                  "https://github.com/verivital/ARCH-COMP2024"),
}


_WORK_UNIT = {"zonotopes": "zonotope-steps", "cells": "cell images"}


def anchor_of(plant_label: str) -> tuple:
    return ANCHORS.get(plant_label.split(" ")[0], ("none", None, ""))


def plants_bench(json_path: Path | None, only: list[str] = ()) -> int:
    """Each plant certificate: outcome, fractions, proof CPU time, total wall and CPU time, the anchor beside it."""
    rows = []
    for plant, spec, tree in PLANT_SPECS:
        if not (ROOT / spec).exists() or (only and not any(o in plant for o in only)):
            continue
        t0, c0 = time.perf_counter(), time.process_time()
        report = run_certify(CertifyConfig(spec=ROOT / spec, tree=ROOT / tree), emit=lambda s: None)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        for c in report["certificates"]:
            f = c.get("fractions") or {}
            fal = c.get("falsification") or {}
            rows.append({"plant": plant, "certificate": c["name"], "outcome": c["outcome"], "expect": c["expect"],
                         "ok": c["ok"],
                         "proved": f.get("proved"), "unknown": f.get("unknown"), "refuted": f.get("refuted"),
                         "work": c.get("boxes_propagated", c.get("work")), "budget": c.get("budget"),
                         "worst": fal.get("worst_score", (fal.get("worst_case") or {}).get("score")),
                         "failures": fal.get("failures"),
                         "unit": _WORK_UNIT.get(c.get("sets"), "cells" if c.get("kind") == "invariant" else "box-steps"),
                         "proof_cpu": round(c.get("proof_cpu_seconds", c["cpu_seconds"]), 2),
                         "cpu": round(c["cpu_seconds"], 2), "wall": round(c["seconds"], 2),
                         "summary": c.get("summary", c.get("set_summary"))})
        rows.append({"plant": plant, "certificate": "(whole spec)", "wall": round(wall, 2), "cpu": round(cpu, 2)})
    print("| plant | certificate | outcome (expect) | proved / refuted / unknown | work / budget | Gymnasium or MuJoCo "
          "worst (failures) | proof CPU s | CPU s | wall s | anchor's published time |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        frac = ("" if r.get("proved") is None else
                f"{100 * r['proved']:.4g}% / {100 * r['refuted']:.4g}% / {100 * r['unknown']:.4g}%")
        work = f"{r['work']} / {r['budget']} {r['unit']}" if r.get("budget") else ""
        worst = f"{r['worst']:.3g} ({r['failures']})" if r.get("worst") is not None else ""
        print(f"| {r['plant']} | {r['certificate']} | {r.get('outcome', '')}"
              f"{' (' + r['expect'] + ')' if r.get('expect') else ''}{'' if r.get('ok', True) else ' NOT AS EXPECTED'} | "
              f"{frac} | {work} | {worst} | "
              f"{r.get('proof_cpu', '')} | {r['cpu']} | {r['wall']} | "
              f"{_published(anchor_of(r['plant'])) if r['certificate'] == '(whole spec)' else ''} |")
    print("\nAnchors (ARCH-COMP AINNCS; what they verify is a neural network, over-approximated), per plant:")
    for plant, _, _ in PLANT_SPECS:
        what, seconds, src = anchor_of(plant)
        print(f"- {plant}: {what}; published time: {_published((what, seconds, src))}; source: {src}")
    print(f"- the result tables: {REPORTS}")
    print("CPU s is this process's CPU time (it does not swell with the machine's load); wall s does.")
    if json_path:
        json_path.write_text(json.dumps({"rows": rows, "anchors": ANCHORS, "reports": REPORTS}, indent=1))


def _published(anchor: tuple) -> str:
    return f"{anchor[1]} s" if anchor[1] is not None else "no per-benchmark time found"
    return 0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--spec", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--tree", action="append", default=[], metavar="LABEL=PATH", help="another tree to certify")
    ap.add_argument("--plants", action="store_true", help="time the plant certificates instead")
    ap.add_argument("--only", action="append", default=[], metavar="PLANT",
                    help="with --plants: only the plants whose label holds this (repeatable)")
    a = ap.parse_args()
    if a.plants:
        return plants_bench(a.json, a.only)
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
