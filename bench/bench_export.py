"""Cost of one controller call, side by side: the exported C, the exported Python, scikit-learn and the teacher.

    python bench/bench_export.py [--tree generated/tree.json] [--states 4096] [--passes 2000]
                                 [--cc clang] [--cflags "-O3 -march=native -ffp-contract=fast"] [--c-only]

  C act (states cycled)  <prefix>_act from `treegen export --format c`, compiled now with --cc --cflags
                         (default: cc -O2) as its own
                         translation unit, called by bench/export_timing_loop.c over visited-like states
                         (the branch predictor cannot learn the path)
  C act (one state)      the same, one state repeated: the best case
  Python act             act(obs) of `treegen export --format py` on a list of floats
  Tree.predict (1 state) treegen.tree.Tree.predict on one state (the reference semantics, vectorised for batches)
  sklearn predict        DecisionTreeRegressor.predict on one sample: a tree of the same depth fitted here on the
                         tree's own answers (single-sample cost is overhead, nearly independent of the tree)
  teacher forward        the shipped TD3 actor (treegen.teacher.Teacher), one observation, torch.no_grad
Ratios are against the C call. Numbers are medians of --repeats runs.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import timeit
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from treegen import tree as tree_mod  # noqa: E402
from treegen.export import export  # noqa: E402
from treegen.export.fmu import c_compiler  # noqa: E402


def states_like_the_plant(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, 4)) * [0.1, 0.03, 0.2, 0.2]


def per_call(fn, arg, number: int, repeats: int) -> float:
    """Median seconds per call of fn(arg)."""
    return statistics.median(timeit.repeat(lambda: fn(arg), number=number, repeat=repeats)) / number


def c_ns_per_call(tree_path: Path, states: np.ndarray, passes: int, repeats: int, work: Path,
                  cc: list[str] | None = None, cflags: tuple[str, ...] = ("-O2",)) -> tuple[float, float]:
    c_file = next(p for p in export(tree_path, "c", work / "c") if p.suffix == ".c")
    name = c_file.stem
    exe = work / "loop"
    cmd = [*(cc or c_compiler()), "-std=c99", *cflags, f"-I{c_file.parent}", f'-DCONTROLLER_HEADER="{name}.h"',
           f"-DCONTROLLER_ACT={name}_act", f"-DN_INPUTS={states.shape[1]}", str(ROOT / "bench" / "export_timing_loop.c"),
           str(c_file), "-o", str(exe)]
    subprocess.run(cmd, check=True)
    data = work / "states.bin"
    np.ascontiguousarray(states, dtype="<f8").tofile(data)
    out = []
    for mode in (0, 1):
        runs = [float(subprocess.run([str(exe), str(data), str(len(states)), str(passes), str(mode)], check=True,
                                     capture_output=True, text=True).stdout.split()[0]) for _ in range(repeats)]
        out.append(statistics.median(runs))
    return out[0], out[1]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tree", type=Path, default=ROOT / "generated" / "tree.json")
    p.add_argument("--states", type=int, default=4096)
    p.add_argument("--passes", type=int, default=2000)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--cc", help="the C compiler for the C rows (default: $CC, else cc)")
    p.add_argument("--cflags", default="-O2", help="its flags after -std=c99 (default: -O2)")
    p.add_argument("--c-only", action="store_true", help="time the C rows only")
    a = p.parse_args()
    tree = tree_mod.load(a.tree)
    states = states_like_the_plant(a.states)
    rows = []
    with tempfile.TemporaryDirectory(prefix="treegen-bench-") as tmp:
        work = Path(tmp)
        c_cycled, c_one = c_ns_per_call(a.tree, states, a.passes, a.repeats, work, a.cc and a.cc.split(),
                                        tuple(a.cflags.split()))
        rows += [("C act (states cycled)", c_cycled), ("C act (one state)", c_one)]
        if a.c_only:
            _print(a, tree, rows, c_cycled)
            return 0

        import importlib.util

        spec = importlib.util.spec_from_file_location("bench_controller", export(a.tree, "py", work / "py")[0])
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        as_lists = states.tolist()
        act = module.act
        n = len(as_lists)

        def python_pass(_):
            for s in as_lists:
                act(s)

        rows.append(("Python act", per_call(python_pass, None, 20, a.repeats) / n * 1e9))
        rows.append(("Tree.predict (1 state)", per_call(tree.predict, states[:1], 2000, a.repeats) * 1e9))

    from sklearn.tree import DecisionTreeRegressor

    x = tree.feature_values(states)
    model = DecisionTreeRegressor(max_depth=tree.depth, random_state=0).fit(x, tree.predict(states))
    rows.append(("sklearn predict (1 sample)", per_call(model.predict, x[:1], 1000, a.repeats) * 1e9))

    try:
        import torch

        from treegen.teacher import Teacher

        teacher = Teacher()
        obs = torch.as_tensor(states[:1], dtype=torch.float32)

        def forward(o):
            with torch.no_grad():
                return teacher.actor(o)

        torch.set_num_threads(1)
        rows.append(("teacher forward (1 obs)", per_call(forward, obs, 1000, a.repeats) * 1e9))
    except Exception as e:  # no shipped teacher yet, or torch missing
        print(f"teacher row skipped: {type(e).__name__}: {e}")

    _print(a, tree, rows, c_cycled)
    return 0


def _print(a, tree, rows, c_cycled: float) -> None:
    print(f"tree {a.tree} ({len(tree.leaves)} leaves, depth {tree.depth}); {a.states} states, medians of {a.repeats}; "
          f"C: {a.cc or 'cc'} -std=c99 {a.cflags}")
    print(f"{'':28s} {'per call':>12s} {'x C (cycled)':>14s}")
    for label, ns in rows:
        text = f"{ns:9.1f} ns" if ns < 10_000 else f"{ns / 1000:9.2f} us"
        print(f"{label:28s} {text:>12s} {ns / c_cycled:14.1f}")


if __name__ == "__main__":
    sys.exit(main())
