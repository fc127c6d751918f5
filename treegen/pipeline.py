"""Every stage on defaults into one folder: distil, evaluate, export, verify, co-simulate, report."""

from __future__ import annotations

import time
from pathlib import Path

from treegen.resources import repo_file


def run_pipeline(out: Path, teacher_dir=None, episodes: int = 50) -> int:
    """Run the stages through the CLI itself, so the pipeline is exactly what a user would type."""
    from treegen.cli import main

    out = Path(out)
    tree = out / "tree.json"
    export_dir = out / "export"
    teacher = ["--teacher", str(teacher_dir)] if teacher_dir else []
    spec = repo_file("verify/default.toml")
    stages = [
        ("distill", ["distill", "--out", str(out), "--episodes", str(episodes), *teacher]),
        ("export py", ["export", str(tree), "--format", "py", "--out", str(export_dir)]),
        ("export c", ["export", str(tree), "--format", "c", "--out", str(export_dir)]),
        ("export fmu", ["export", str(tree), "--format", "fmu", "--out", str(export_dir)]),
        ("verify", ["verify", str(tree), "--spec", str(spec), "--report", str(out / "verify.json"),
                    "--generated", str(export_dir), *teacher]),
        ("cosim", ["cosim", str(export_dir / "treegen_controller.fmu"), "--tree", str(tree), "--episodes",
                   str(episodes), "--report", str(out / "cosim.json")]),
        ("report", ["report", str(tree), "--out", str(out / "report"), "--verify-report", str(out / "verify.json"),
                    "--metrics", str(out / "metrics.json"), *teacher]),
    ]
    for name, argv in stages:
        print(f"== {name}: treegen {' '.join(argv)}", flush=True)
        start = time.time()
        code = main(argv)
        print(f"== {name}: exit {code} in {time.time() - start:.1f} s", flush=True)
        if code != 0:
            print(f"pipeline stopped at {name}", flush=True)
            return code
    print(f"done: open {out / 'report' / 'index.html'}")
    return 0
