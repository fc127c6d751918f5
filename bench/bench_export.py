"""Cost of one controller call, side by side: the exported C, the exported Python, scikit-learn and the teacher.

    python bench/bench_export.py [--tree generated/tree.json] [--states 4096] [--passes 2000]
                                 [--cc clang] [--cflags "-O3 -march=native -ffp-contract=fast"] [--c-only]
                                 [--baseline DIR]
    python bench/bench_export.py --vs-m2cgen [--tree generated/tree.json] [--compile-depth 13] [--repeats 3]

  C act (states cycled)  <prefix>_act from `treegen export --format c`, compiled now with --cc --cflags
                         (default: cc -O2) as its own
                         translation unit, called by bench/export_timing_loop.c over visited-like states
                         (the branch predictor cannot learn the path)
  C act (one state)      the same, one state repeated: the best case
  Python act (list)      act(obs) of `treegen export --format py` on a list of floats
  Python act (numpy row) the same on a row of a float64 array (what gymnasium hands over)
  Tree.predict (1 state) treegen.tree.Tree.predict on one state (the reference semantics, vectorised for batches)
  sklearn predict        DecisionTreeRegressor.predict on one sample: a tree of the same depth fitted here on the
                         tree's own answers (single-sample cost is overhead, nearly independent of the tree)
  teacher forward        the shipped TD3 actor (treegen.teacher.Teacher), one observation, torch.no_grad
--baseline DIR times an earlier export (DIR/<name>.c with its .h, DIR/<name>.py) in the same runs, interleaved
with the fresh one, e.g. the committed generated/ of an older commit (`git show REV:generated/c/...`).
Ratios are against the C call. Numbers are medians of --repeats runs.

--vs-m2cgen compares with m2cgen 0.10 (`pip install m2cgen==0.10.0`; a bench-only tool, not a dependency) on the
same tree: m2cgen reads a scikit-learn model, so the tree file's nodes are copied into a DecisionTreeRegressor's
arrays (structure, thresholds, leaf values; m2cgen's score() takes the feature vector, so it does not compute
the derived feature, and it tests input <= threshold in double without the float32 rule or NaN routing). It
prints the C source sizes for --tree (treegen's default and --comments rules, m2cgen's), then the wall time of
`cc -std=c99 -O2 -c` on each for a synthetic depth --compile-depth tree (bench_verify.deep_tree), interleaved.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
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


def timing_loop(c_file: Path, n_inputs: int, exe: Path, cc: list[str] | None = None,
                cflags: tuple[str, ...] = ("-O2",)) -> Path:
    """bench/export_timing_loop.c linked with one exported <name>.c (a separate translation unit)."""
    name = c_file.stem
    cmd = [*(cc or c_compiler()), "-std=c99", *cflags, f"-I{c_file.parent}", f'-DCONTROLLER_HEADER="{name}.h"',
           f"-DCONTROLLER_ACT={name}_act", f"-DN_INPUTS={n_inputs}", str(ROOT / "bench" / "export_timing_loop.c"),
           str(c_file), "-o", str(exe)]
    subprocess.run(cmd, check=True)
    return exe


def c_ns_per_call(exes: list[Path], states: np.ndarray, passes: int, repeats: int, work: Path) -> list[tuple]:
    """(cycled, one state) median ns per call for each timing loop, their runs interleaved."""
    data = work / "states.bin"
    np.ascontiguousarray(states, dtype="<f8").tofile(data)
    runs = {(k, mode): [] for k in range(len(exes)) for mode in (0, 1)}
    for _ in range(repeats):
        for k, exe in enumerate(exes):
            for mode in (0, 1):
                out = subprocess.run([str(exe), str(data), str(len(states)), str(passes), str(mode)], check=True,
                                     capture_output=True, text=True).stdout
                runs[k, mode].append(float(out.split()[0]))
    return [(statistics.median(runs[k, 0]), statistics.median(runs[k, 1])) for k in range(len(exes))]


def load_module(path: Path, name: str):
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def python_ns_per_call(acts: list, states: np.ndarray, repeats: int) -> list[tuple[float, float]]:
    """(list of floats, numpy row) median ns per act call for each act, interleaved."""
    as_lists, as_rows = states.tolist(), list(states)
    runs = {(k, kind): [] for k in range(len(acts)) for kind in (0, 1)}
    for _ in range(repeats):
        for k, act in enumerate(acts):
            for kind, rows in enumerate((as_lists, as_rows)):
                t0 = time.perf_counter()
                for _pass in range(5):
                    for s in rows:
                        act(s)
                runs[k, kind].append((time.perf_counter() - t0) / (5 * len(rows)) * 1e9)
    return [(statistics.median(runs[k, 0]), statistics.median(runs[k, 1])) for k in range(len(acts))]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tree", type=Path, default=ROOT / "generated" / "tree.json")
    p.add_argument("--states", type=int, default=4096)
    p.add_argument("--passes", type=int, default=2000)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--cc", help="the C compiler for the C rows (default: $CC, else cc)")
    p.add_argument("--cflags", default="-O2", help="its flags after -std=c99 (default: -O2)")
    p.add_argument("--c-only", action="store_true", help="time the C rows only")
    p.add_argument("--baseline", type=Path, help="an earlier export's folder (<name>.c, .h, .py) timed beside")
    p.add_argument("--vs-m2cgen", action="store_true", help="sizes and compile times against m2cgen instead")
    p.add_argument("--compile-depth", type=int, default=13, help="depth of the tree --vs-m2cgen compiles")
    a = p.parse_args()
    if a.vs_m2cgen:
        return vs_m2cgen(a)
    tree = tree_mod.load(a.tree)
    states = states_like_the_plant(a.states)
    cc, cflags = a.cc and a.cc.split(), tuple(a.cflags.split())
    rows = []
    with tempfile.TemporaryDirectory(prefix="treegen-bench-") as tmp:
        work = Path(tmp)
        c_file = next(p for p in export(a.tree, "c", work / "c") if p.suffix == ".c")
        exes = [timing_loop(c_file, states.shape[1], work / "loop", cc, cflags)]
        if a.baseline:
            exes.append(timing_loop(a.baseline / c_file.name, states.shape[1], work / "loop_baseline", cc, cflags))
        c_times = c_ns_per_call(exes, states, a.passes, a.repeats, work)
        c_cycled = c_times[0][0]
        for suffix, (cycled, one) in zip(("", ", baseline"), c_times):
            rows += [(f"C act (states cycled){suffix}", cycled), (f"C act (one state){suffix}", one)]
        if a.c_only:
            _print(a, tree, rows, c_cycled)
            return 0

        acts = [load_module(export(a.tree, "py", work / "py")[0], "bench_controller").act]
        if a.baseline:
            acts.append(load_module(a.baseline / f"{c_file.stem}.py", "bench_baseline").act)
        for suffix, (on_list, on_row) in zip(("", ", baseline"), python_ns_per_call(acts, states, a.repeats)):
            rows += [(f"Python act (list){suffix}", on_list), (f"Python act (numpy row){suffix}", on_row)]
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
          f"C: {a.cc or 'cc'} -std=c99 {a.cflags}" + (f"; baseline {a.baseline}" if a.baseline else ""))
    print(f"{'':34s} {'per call':>12s} {'x C (cycled)':>14s}")
    for label, ns in rows:
        text = f"{ns:9.1f} ns" if ns < 10_000 else f"{ns / 1000:9.2f} us"
        print(f"{label:34s} {text:>12s} {ns / c_cycled:14.1f}")


# --- against m2cgen --------------------------------------------------------------------------------------------
def sklearn_twin(tree: tree_mod.Tree):
    """A DecisionTreeRegressor whose arrays are the tree file's nodes (ids, features, thresholds, leaf values)."""
    from sklearn.tree import DecisionTreeRegressor
    from sklearn.tree._tree import Tree as SkTree

    if tree.has_affine_leaves:
        raise SystemExit("--vs-m2cgen needs a tree of constant leaves (m2cgen's trees have no laws)")
    n_features = len(tree.features)
    model = DecisionTreeRegressor(max_depth=1).fit(np.arange(8.0 * n_features).reshape(8, n_features), np.arange(8.0))
    dtype = model.tree_.__getstate__()["nodes"].dtype
    nodes = np.zeros(len(tree.nodes), dtype=dtype)
    values = np.zeros((len(tree.nodes), 1, 1))
    for nd in tree.nodes:
        row = {"left_child": -1, "right_child": -1, "feature": -2, "threshold": -2.0, "n_node_samples": nd.samples,
               "weighted_n_node_samples": float(nd.samples)}
        if nd.is_leaf:
            values[nd.id, 0, 0] = nd.value
        else:
            row.update(left_child=nd.left, right_child=nd.right, feature=nd.feature, threshold=nd.threshold,
                       missing_go_to_left=int(nd.missing_left))
        for field, value in row.items():
            if field in dtype.names:
                nodes[nd.id][field] = value
    twin = SkTree(n_features, np.array([1], dtype=np.intp), 1)
    twin.__setstate__({"max_depth": tree.depth, "node_count": len(tree.nodes), "nodes": nodes, "values": values})
    model.tree_ = twin
    return model


def m2cgen_c(tree: tree_mod.Tree, out: Path) -> Path:
    try:
        import m2cgen
    except ImportError:
        raise SystemExit("--vs-m2cgen needs m2cgen: pip install m2cgen==0.10.0") from None
    out.write_text(m2cgen.export_to_c(sklearn_twin(tree)))
    return out


def compile_seconds(c_file: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run([*c_compiler(), "-std=c99", "-O2", f"-I{c_file.parent}", "-c", str(c_file), "-o",
                    str(c_file.with_suffix(".o"))], check=True)
    return time.perf_counter() - t0


def vs_m2cgen(a) -> int:
    with tempfile.TemporaryDirectory(prefix="treegen-bench-") as tmp:
        work = Path(tmp)

        def sources(tree_path: Path, tag: str) -> dict[str, Path]:
            tree = tree_mod.load(tree_path)
            return {"treegen (default)": next(p for p in export(tree_path, "c", work / f"{tag}-min") if p.suffix == ".c"),
                    "treegen --comments rules": next(p for p in export(tree_path, "c", work / f"{tag}-rules",
                                                                       comments="rules") if p.suffix == ".c"),
                    "m2cgen 0.10": m2cgen_c(tree, work / f"{tag}-m2cgen.c")}

        tree = tree_mod.load(a.tree)
        print(f"C source size, tree {a.tree} ({len(tree.nodes)} nodes, depth {tree.depth})")
        small = sources(a.tree, "tree")
        m2c = small["m2cgen 0.10"].stat().st_size
        for label, path in small.items():
            size = path.stat().st_size
            print(f"  {label:26s} {size:9d} bytes {size / m2c:6.2f}x m2cgen")

        from bench_verify import deep_tree

        deep = work / "deep.json"
        tree_mod.save(deep_tree(a.compile_depth), deep)
        big = sources(deep, "deep")
        n = len(tree_mod.load(deep).nodes)
        times = {label: [] for label in big}
        for _ in range(a.repeats):
            for label, path in big.items():
                times[label].append(compile_seconds(path))
        print(f"cc -std=c99 -O2 -c, synthetic depth-{a.compile_depth} tree ({n} nodes), median of {a.repeats}, "
              f"interleaved ({' '.join(c_compiler())})")
        base = statistics.median(times["m2cgen 0.10"])
        for label, path in big.items():
            s = statistics.median(times[label])
            print(f"  {label:26s} {s:7.2f} s {s / base:6.2f}x m2cgen   ({path.stat().st_size / 1e6:.2f} MB source)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
