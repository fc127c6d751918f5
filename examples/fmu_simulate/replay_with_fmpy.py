"""Drive the exported FMU the way a simulation tool does: fmpy.simulate_fmu fed from a recorded input table.

    python examples/fmu_simulate/replay_with_fmpy.py generated/fmu/treegen_controller.fmu --tree generated/tree.json
    python examples/fmu_simulate/replay_with_fmpy.py treegen_controller.fmu --table recorded.csv   # replay a table

With --tree it first records one closed-loop episode of the tree in Python against MuJoCo InvertedPendulum-v5
(columns time, the tree's inputs, and the tree's force; written to --table if given, in fmpy's CSV format, so
`fmpy simulate FMU --input-file TABLE --output-interval 0.04` replays it too). Then fmpy.simulate_fmu runs the FMU
as a Co-Simulation slave over that table, one 0.04 s communication step per row, and the script checks that the
FMU's force equals the recorded force at every step. Exit 0 if it does, 1 if not, 2 on a usage error.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from fmpy import read_model_description, simulate_fmu
from fmpy.util import read_csv, write_csv

from treegen import plant
from treegen import tree as tree_mod
from treegen.cosim import Loop, Scenario, tree_policy


def record(tree_path: Path, steps: int, seed: int, init_noise: float) -> np.ndarray:
    """One episode of the tree in the loop as a structured table: time, each input, force."""
    tree = tree_mod.load(tree_path)
    ep = Loop(Scenario(episodes=1, steps=steps, seed=seed, init_noise=init_noise)).run(tree_policy(tree), 0)
    n = ep.length
    columns = [("time", np.float64)] + [(name, np.float64) for name in tree.inputs] + [(tree.action_name, np.float64)]
    table = np.zeros(n, dtype=columns)
    table["time"] = np.arange(n) * plant.CONTROL_PERIOD  # the very points fmpy communicates at: k * step
    for name in tree.inputs:
        table[name] = ep.seen[:n, plant.OBS_NAMES.index(name)]
    table[tree.action_name] = ep.act[:n]
    return table


def replay(fmu: Path, table: np.ndarray, output: str) -> np.ndarray:
    """The FMU's output at every communication point of fmpy.simulate_fmu over the table's inputs."""
    md = read_model_description(str(fmu))
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    missing = [name for name in inputs if name not in table.dtype.names]
    if missing:
        raise SystemExit(f"replay_with_fmpy: the table has no column for the FMU inputs {missing}")
    h = plant.CONTROL_PERIOD
    result = simulate_fmu(str(fmu), fmi_type="CoSimulation", start_time=0.0, stop_time=len(table) * h,
                          step_size=h, output_interval=h, input=table[["time"] + inputs], output=[output])
    return result[output]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("fmu", type=Path)
    p.add_argument("--tree", type=Path, help="record a fresh episode of this tree (the FMU's source)")
    p.add_argument("--table", type=Path, help="the recorded table: written when --tree is given, else read")
    p.add_argument("--steps", type=int, default=250)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--init-noise", type=float, default=0.1, help="a wide start, so the table exercises the tree")
    p.add_argument("--output", default="force", help="the FMU's output variable")
    a = p.parse_args(argv)
    if a.tree is not None:
        table = record(a.tree, a.steps, a.seed, a.init_noise)
        if a.table is not None:
            write_csv(str(a.table), table)
    elif a.table is not None:
        table = read_csv(str(a.table))
    else:
        p.error("give --tree (record an episode) or --table (replay a recorded one)")
    if a.output not in table.dtype.names:
        p.error(f"the table has no recorded {a.output!r} column to compare with")

    out = replay(a.fmu, table, a.output)
    # fmpy samples the output at t = 0 after initialisation, then at the end of each step: the value at row k + 1
    # is the answer to the inputs set for step k (inputs held over the step), so it lines up with table row k.
    expected = table[a.output]
    got = out[1 : len(expected) + 1]
    diff = np.abs(got - expected)
    print(f"fmpy.simulate_fmu: {len(expected)} communication steps of {plant.CONTROL_PERIOD} s, "
          f"max |{a.output}_fmu - {a.output}_recorded| = {diff.max():.17g}")
    bad = np.flatnonzero(diff != 0)
    if out[0] != expected[0] or len(bad):
        k = int(bad[0]) if len(bad) else 0
        state = ", ".join(f"{n}={table[n][k]!r}" for n in table.dtype.names if n not in ("time", a.output))
        print(f"MISMATCH at step {k} (t = {table['time'][k]!r} s): inputs [{state}], FMU {got[k]!r}, "
              f"recorded {expected[k]!r}")
        return 1
    print("the FMU reproduces the recorded actions exactly")
    return 0


if __name__ == "__main__":
    sys.exit(main())
