"""The embedding examples: a plain C simulation linking the exported C, and fmpy.simulate_fmu on a recorded table."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from treegen import plant
from treegen import tree as tree_mod

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
SAMPLE = Path(__file__).parent / "data" / "sample_tree.json"
CC = shutil.which("cc") or shutil.which("gcc")
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}


def build_c_sim(tree_path: Path, out: Path) -> Path:
    """The C example compiled against a tree's exported C source (the example itself warning-free)."""
    from treegen.export import export

    export(tree_path, "c", out, name="treegen_controller")
    flags = ["-std=c99", "-O2", "-I", str(out)]
    run = lambda *cmd: subprocess.run([CC, *cmd], check=True, capture_output=True, text=True)  # noqa: E731
    run(*flags, "-Wall", "-Wextra", "-Werror", "-pedantic", "-c", str(EXAMPLES / "c_cartpole" / "cartpole_sim.c"),
        "-o", str(out / "cartpole_sim.o"))
    run(*flags, "-c", str(out / "treegen_controller.c"), "-o", str(out / "treegen_controller.o"))
    exe = out / "cartpole_sim"
    run(str(out / "cartpole_sim.o"), str(out / "treegen_controller.o"), "-lm", "-o", str(exe))
    return exe


@pytest.fixture(scope="module")
def c_sim(tmp_path_factory):
    if CC is None:
        pytest.skip("no C compiler")
    return build_c_sim(SAMPLE, tmp_path_factory.mktemp("c_example"))


def _run_c(exe, *args):
    proc = subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True)
    rows = np.genfromtxt(proc.stdout.splitlines(), delimiter=",", names=True)
    return proc, np.atleast_1d(rows)


@pytest.mark.parametrize("start", [(0.0, 0.05, 0.0, 0.0), (0.1, -0.02, 0.3, 0.5)])
def test_c_simulation_acts_as_the_tree_on_every_state(c_sim, start):
    proc, rows = _run_c(c_sim, 300, *start)
    assert proc.returncode in (0, 1), proc.stderr
    states = np.column_stack([rows[n] for n in plant.OBS_NAMES])
    assert np.array_equal(states[0], start)
    assert np.array_equal(rows["force"], tree_mod.load(SAMPLE).predict(states))  # %.17g round-trips exactly
    assert proc.stderr.startswith("balanced" if proc.returncode == 0 else "fell")
    assert len(rows) == (300 if proc.returncode == 0 else len(rows))


def test_c_plant_steps_like_mujoco(c_sim):
    """Each control step of the hand-written cart-pole matches MuJoCo InvertedPendulum-v5 from the same state."""
    _, rows = _run_c(c_sim, 200, 0.0, 0.1, 0.0, -0.2)
    states = np.column_stack([rows[n] for n in plant.OBS_NAMES])
    env = plant.make_env()
    env.reset(seed=0)
    compared = 0
    for k in range(len(rows) - 1):
        if np.abs(states[k : k + 2, 0]).max() >= 1.0:  # the slider's joint limit, which the C model leaves out
            break
        env.set_state(states[k, :2], states[k, 2:])
        obs, *_ = env.step(np.clip([rows["force"][k]], plant.ACTION_LOW, plant.ACTION_HIGH))
        np.testing.assert_allclose(obs, states[k + 1], rtol=0, atol=1e-12)
        compared += 1
    assert compared >= 20


def test_the_default_controller_balances_the_c_plant(tmp_path):
    """generated/tree.json, exported to C, keeps the pole up for a whole episode from an evaluation start state."""
    default = ROOT / "generated" / "tree.json"
    if CC is None or not default.exists():
        pytest.skip("needs a C compiler and generated/tree.json")
    from treegen import cosim

    start = cosim.Loop(cosim.Scenario(episodes=1)).batch.reset([1000])[0]
    proc, rows = _run_c(build_c_sim(default, tmp_path), plant.EPISODE_STEPS, *(repr(float(v)) for v in start))
    assert proc.returncode == 0, proc.stderr
    assert len(rows) == plant.EPISODE_STEPS and proc.stderr.startswith("balanced")


def test_c_simulation_rejects_bad_arguments(c_sim):
    proc = subprocess.run([str(c_sim), "10", "a", "b", "c", "d"], capture_output=True, text=True)
    assert proc.returncode == 2 and "not a number" in proc.stderr
    proc = subprocess.run([str(c_sim), "10", "1"], capture_output=True, text=True)
    assert proc.returncode == 2 and "usage" in proc.stderr


# sample_fmu (built once per session) comes from conftest.py


def test_fmpy_simulate_fmu_replays_a_recorded_table(sample_fmu, tmp_path):
    script = EXAMPLES / "fmu_simulate" / "replay_with_fmpy.py"
    table = tmp_path / "recorded.csv"
    rec = subprocess.run([sys.executable, str(script), str(sample_fmu), "--tree", str(SAMPLE), "--steps", "80",
                          "--table", str(table)], capture_output=True, text=True, cwd=ROOT, env=ENV)
    assert rec.returncode == 0, rec.stdout + rec.stderr
    assert "max |force_fmu - force_recorded| = 0" in rec.stdout and "exactly" in rec.stdout
    assert table.read_text().splitlines()[0] == '"time","x","theta","x_dot","theta_dot","force"'
    again = subprocess.run([sys.executable, str(script), str(sample_fmu), "--table", str(table)],
                           capture_output=True, text=True, cwd=ROOT, env=ENV)
    assert again.returncode == 0, again.stdout + again.stderr


def test_fmpy_replay_reports_a_tampered_table(sample_fmu, tmp_path):
    script = EXAMPLES / "fmu_simulate" / "replay_with_fmpy.py"
    table = tmp_path / "recorded.csv"
    subprocess.run([sys.executable, str(script), str(sample_fmu), "--tree", str(SAMPLE), "--steps", "30",
                    "--table", str(table)], check=True, capture_output=True, cwd=ROOT, env=ENV)
    lines = table.read_text().splitlines()
    cells = lines[5].split(",")
    cells[-1] = repr(float(cells[-1]) + 0.5)  # the recorded force of step 4 no longer matches its inputs
    lines[5] = ",".join(cells)
    table.write_text("\n".join(lines) + "\n")
    proc = subprocess.run([sys.executable, str(script), str(sample_fmu), "--table", str(table)],
                          capture_output=True, text=True, cwd=ROOT, env=ENV)
    assert proc.returncode == 1 and "MISMATCH at step 4" in proc.stdout
