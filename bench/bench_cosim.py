"""Control steps per second of the FMU in the loop against the Python tree in the loop and plain plant stepping.

    python bench/bench_cosim.py [--tree generated/tree.json] [--episodes 10] [--steps 1000] [--repeats 3]

Every loop is treegen.cosim.Loop on MuJoCo InvertedPendulum-v5 with the same seeds, so every row runs the very same
trajectories (checked); only the controller differs:
  plant only        the tree's recorded actions replayed from a list: the cost of the plant and the loop itself
  python act        the exported Python module's act(obs) (treegen export --format py): the fastest Python tree
  Tree.predict      treegen.tree.Tree.predict on one state: the reference semantics, vectorised for batches
  FMU (cosim)       the FMU as treegen cosim drives it: fmpy loads it, ctypes calls pre-bound, no call logger
  FMU fmpy API      the same FMU through fmpy's FMU2Slave.setReal / doStep / getReal
  FMU call logger   the fmpy API with fmpy's call logger on (to a no-op): what the logger alone costs
Then the controller alone, per call, on the visited states. Prints the FMU's overhead ratio against python act.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from treegen import cosim  # noqa: E402
from treegen import tree as tree_mod  # noqa: E402
from treegen.export import export  # noqa: E402


def load_python_act(path: Path):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.act


def fmpy_api_policy(fmu_path: Path, tree, call_logger=None):
    """An FMU2Slave driven through fmpy's high-level per-call API: (reset, act, close)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu_path))
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    vr_in, vr_out = [vrs[n] for n in tree.inputs], [vrs[tree.action_name]]
    unzipdir = extract(str(fmu_path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=md.coSimulation.modelIdentifier,
                    fmiCallLogger=call_logger)
    fmu.instantiate()
    state = {"k": 0, "started": False}

    def reset():
        if state["started"]:
            fmu.reset()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        state.update(k=0, started=True)

    def act(obs):
        fmu.setReal(vr_in, list(obs))
        fmu.doStep(state["k"] * 0.04, 0.04)
        state["k"] += 1
        return fmu.getReal(vr_out)[0]

    def close():
        fmu.terminate()
        fmu.freeInstance()

    return reset, act, close


def time_loop(loop: cosim.Loop, episodes: int, make_act, reset=None):
    """Seconds and steps for all episodes; make_act(i) gives episode i's policy."""
    steps, runs = 0, []
    t0 = time.process_time()  # CPU time of this process: other jobs on a shared machine count less
    for i in range(episodes):
        if reset is not None:
            reset()
        ep = loop.run(make_act(i), i)
        steps += ep.length
        runs.append(ep)
    return time.process_time() - t0, steps, runs


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default_tree = ROOT / "generated" / "tree.json"
    if not default_tree.exists():
        default_tree = ROOT / "tests" / "data" / "sample_tree.json"
    p.add_argument("--tree", type=Path, default=default_tree)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--repeats", type=int, default=5, help="best of this many interleaved runs")
    a = p.parse_args(argv)

    tree = tree_mod.load(a.tree)
    tmp = Path(tempfile.mkdtemp(prefix="bench-cosim-"))
    fmu_path = next(q for q in export(a.tree, "fmu", tmp, name="treegen_controller") if q.suffix == ".fmu")
    py_path = next(q for q in export(a.tree, "py", tmp, name="treegen_controller_py") if q.suffix == ".py")
    python_act = load_python_act(py_path)
    scenario = cosim.Scenario(episodes=a.episodes, steps=a.steps)
    loop = cosim.Loop(scenario)

    reference = [loop.run(cosim.tree_policy(tree), i) for i in range(a.episodes)]
    recorded = [list(ep.act[: ep.length]) for ep in reference]
    fmu = cosim.FmuController(fmu_path, tree.inputs, tree.action_name)
    fmu_public = cosim.FmuController(fmu_path, tree.inputs, tree.action_name, fast=False)
    fmu3_path = next(q for q in export(a.tree, "fmu3", tmp / "fmu3", name="treegen_controller") if q.suffix == ".fmu")
    fmu3 = cosim.FmuController(fmu3_path, tree.inputs, tree.action_name)
    api_reset, api_act, api_close = fmpy_api_policy(fmu_path, tree)
    log_reset, log_act, log_close = fmpy_api_policy(fmu_path, tree, call_logger=lambda message: None)
    rows = {
        "plant only": (lambda i: _replay(recorded[i]), None),
        "python act": (lambda i: python_act, None),
        "Tree.predict": (lambda i: cosim.tree_policy(tree), None),
        "FMU (cosim)": (lambda i: fmu.act, fmu.reset),
        "FMU public API": (lambda i: fmu_public.act, fmu_public.reset),
        "FMU 3.0 (cosim)": (lambda i: fmu3.act, fmu3.reset),
        "FMU fmpy API": (lambda i: api_act, api_reset),
        "FMU call logger": (lambda i: log_act, log_reset),
    }
    best = {name: float("inf") for name in rows}
    steps_of = {}
    for _ in range(a.repeats):
        for name, (make_act, reset) in rows.items():
            seconds, steps, runs = time_loop(loop, a.episodes, make_act, reset)
            best[name] = min(best[name], seconds)
            steps_of[name] = steps
            if not all(cosim.identical(r, ref) for r, ref in zip(runs, reference)):
                raise SystemExit(f"bench_cosim: the {name} loop left the tree's trajectories")

    visited = np.concatenate([ep.seen[: ep.length] for ep in reference])
    per_call = {}
    for _ in range(a.repeats):
        for name, act, reset in (("python act", python_act, None), ("Tree.predict", cosim.tree_policy(tree), None),
                                 ("FMU (cosim)", fmu.act, fmu.reset), ("FMU public API", fmu_public.act, fmu_public.reset),
                                 ("FMU 3.0 (cosim)", fmu3.act, fmu3.reset), ("FMU fmpy API", api_act, api_reset),
                                 ("FMU call logger", log_act, log_reset)):
            if reset is not None:
                reset()
            t0 = time.process_time()
            for s in visited:
                act(s)
            per_call[name] = min(per_call.get(name, float("inf")), (time.process_time() - t0) / len(visited))
    fmu.close()
    fmu_public.close()
    fmu3.close()
    api_close()
    log_close()

    n = steps_of["python act"]
    print(f"tree {a.tree} ({len(tree.leaves)} leaves, depth {tree.depth}); {a.episodes} episodes, {n} control steps "
          f"per run, best of {a.repeats} (CPU time); python {sys.version.split()[0]}")
    print(f"{'loop':<16} {'steps/s':>10} {'us/step':>9} {'x python act':>13} {'controller us/call':>19}")
    for name in rows:
        us = best[name] / steps_of[name] * 1e6
        call = f"{per_call[name] * 1e6:.2f}" if name in per_call else "-"
        print(f"{name:<16} {steps_of[name] / best[name]:>10.0f} {us:>9.2f} {best[name] / best['python act']:>13.3f} "
              f"{call:>19}")
    ratio = best["FMU (cosim)"] / best["python act"]
    print(f"FMU overhead ratio (FMU loop time / python-act loop time): {ratio:.3f} (aim: <= 1.5)")
    return 0


def _replay(actions):
    """A policy that ignores the state and returns the recorded actions in order."""
    it = iter(actions)
    return lambda obs: next(it)


if __name__ == "__main__":
    sys.exit(main())
