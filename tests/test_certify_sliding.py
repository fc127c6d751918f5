"""CartPole's sliding set (treegen/certify/sliding_set.py): the committed certificate proves it with its pinned work, a
slab narrower than the push needs is refuted, Gymnasium never leaves it (nor the reset box fails to reach it), and
its spec keys are checked before any work."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from treegen import plants
from treegen import tree as tree_mod
from treegen.certify import sliding_set
from treegen.certify.plant_reach import Closed, Work
from treegen.certify.plant_run import gym_states
from treegen.certify.tree_boxes import BoxTree
from treegen.cli import main

ROOT = Path(__file__).resolve().parents[1]
CP_TREE = ROOT / "verify" / "trees" / "cartpole.json"
CP_SPEC = ROOT / "verify" / "certify-cartpole.toml"
THETA, X = 0.20943951023931953, 2.4


def _spec(tmp_path, change: dict | None = None, keep=("sliding",)) -> Path:
    """The committed spec's certificates named in `keep`, without Gymnasium, with `change` applied to its text."""
    text = CP_SPEC.read_text()
    head, *certs = text.split("[[certificate]]")
    head = head.replace("evaluations = 60", "evaluations = 0").replace("samples = 200", "samples = 0")
    certs = [c for c in certs if any(f'name = "{k}"' in c for k in keep)]
    text = head + "".join("[[certificate]]" + c for c in certs)
    for old, new in (change or {}).items():
        assert old in text
        text = text.replace(old, new)
    spec = tmp_path / "spec.toml"
    spec.write_text(text)
    return spec


def _closed_and_set():
    plant = plants.get("CartPole-v1")
    closed = Closed(plant.dynamics, BoxTree(tree_mod.load(CP_TREE), plant.action.n))
    S, _ = sliding_set.sliding_set(closed, plant, None, None, 1.02, np.random.default_rng(0))
    return plant, closed, S


def test_the_sliding_set_and_the_reach_into_it_are_certified_with_their_pinned_work(tmp_path):
    report = tmp_path / "r.json"
    spec = _spec(tmp_path, keep=("sliding", "balance-forever"))
    assert main(["certify", str(CP_TREE), "--spec", str(spec), "--report", str(report)]) == 0
    inv, reach = json.loads(report.read_text())["certificates"]
    assert inv["outcome"] == "certified" and inv["work"] == PINNED_CELLS and inv["set"]["kind"] == "sliding set"
    ext = inv["set"]["extent"]
    assert ext["theta"][1] < 0.8 * THETA and ext["x"][1] < 0.7 * X  # inside the safe set, with room
    assert reach["outcome"] == "certified" and reach["fractions"]["proved"] == 1.0
    assert reach["boxes_propagated"] == PINNED_ZONOTOPE_STEPS and reach["steps_to_goal_max"] <= 8
    assert reach["joined_invariant"]["half"] == inv["set"]["half"] and "forever" in reach["proved"]


PINNED_CELLS = 908  # cell pieces the invariance proof maps
PINNED_ZONOTOPE_STEPS = 1422  # zonotope-steps the reset box takes to reach the set


def test_a_slab_narrower_than_the_push_needs_is_not_proved(tmp_path):
    """sigma 13.9 (the designed set's is 14.83): a state near s = 0 is pushed past the slab's far side."""
    _, _, S = _closed_and_set()
    radii = ", ".join(repr(float(v)) for v in S.half[1:])
    spec = _spec(tmp_path, {"margin = 1.02": f"sigma = 13.9\nradii = [{radii}]"}, keep=("sliding", "balance-forever"))
    report = tmp_path / "r.json"
    assert main(["certify", str(CP_TREE), "--spec", str(spec), "--report", str(report)]) == 1
    inv, reach = json.loads(report.read_text())["certificates"]
    assert inv["outcome"] == "refuted" and inv["counterexample"]["successor_gauge"] > 1
    assert reach["outcome"] == "unknown" and reach["fractions"]["proved"] == 0.0  # nothing to join
    # the same set on cells alone (no float search first): not proved either
    plant, closed, _ = _closed_and_set()
    narrow, _ = sliding_set.sliding_set(closed, plant, 13.9, S.half[1:], 1.02, None)
    res = sliding_set.prove_invariant(closed, plant, narrow, (8, 4, 4, 4), max_depth=4, max_splits=2, work=Work(10**5))
    assert res.verdict != "proved"


def test_a_set_that_sticks_out_of_the_limits_is_not_proved(tmp_path):
    spec = _spec(tmp_path, {"limits = { x = [-2.4, 2.4], theta = [-0.20943951023931953, 0.20943951023931953] }":
                            "limits = { x = [-2.4, 2.4], theta = [-0.1, 0.1] }"})
    report = tmp_path / "r.json"
    assert main(["certify", str(CP_TREE), "--spec", str(spec), "--report", str(report)]) == 1
    (inv,) = json.loads(report.read_text())["certificates"]
    assert inv["outcome"] == "unknown" and "not inside the limits box" in inv["verdict"] and inv["work"] == 0


def test_gymnasium_never_leaves_the_set_and_the_reset_box_reaches_it():
    """Gymnasium's env.step from states on the set's faces stays in it; from the reset box (its 16 corners and
    random states) it is inside within 8 steps, then stays; nothing leaves |x| <= 2.4, |theta| <= 12 deg."""
    plant, closed, S = _closed_and_set()
    lo, hi = S.extent()
    assert np.all(hi[[0, 2]] < [X, THETA]) and np.all(lo[[0, 2]] > [-X, -THETA])
    rng = np.random.default_rng(5)
    faces = S.sample(rng, 30, faces=True)
    corners = np.array(np.meshgrid(*[[-0.05, 0.05]] * 4)).reshape(4, -1).T
    resets = np.vstack([corners, rng.uniform(-0.05, 0.05, size=(14, 4))])
    env = plant.make_env()
    for x0, enter in [(x, 0) for x in faces] + [(x, 8) for x in resets]:
        states = np.array(gym_states(plant, closed, x0, 120, env))
        assert len(states) == 121  # never terminated
        assert np.all(S.gauge(states[enter:]) <= 1)
        assert np.all(np.abs(states[:, [0, 2]]) <= [X, THETA])


@pytest.mark.parametrize("change,needle", [
    ({'shape = "sliding"': 'shape = "slab"'}, "'slab' is not one of ellipsoid, sliding"),
    ({"margin = 1.02": "margin = 0.9"}, "margin: 0.9 is outside [1.0, 10.0]"),
    ({"margin = 1.02": "sigma = 14.0"}, "radii: give sigma and radii together"),
    ({"margin = 1.02": "sigma = 14.0\nradii = [1.0, 0.3]"}, "radii: expected 3 positive numbers"),
    ({"margin = 1.02": "sigma = 14.0\nradii = [1.0, 0.3, -0.1]"}, "radii: expected 3 positive numbers"),
    ({"divisions = [8, 4, 4, 4]": "divisions = [8, 4, 4]"}, "divisions: expected 4 whole numbers in 1..64"),
    ({"divisions = [8, 4, 4, 4]": "divisions = [8, 4, 0, 4]"}, "divisions: expected 4 whole numbers in 1..64"),
    ({"margin = 1.02": "margin = 1.02\nq = [1, 1, 1, 1]"}, "q: a sliding set does not read it"),
    ({'shape = "sliding"\n': ""}, 'margin: only a sliding set reads it: add shape = "sliding"'),
])
def test_bad_sliding_keys_are_one_line_exit_2(tmp_path, capsys, change, needle):
    spec = _spec(tmp_path, change)
    assert main(["certify", str(CP_TREE), "--spec", str(spec)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("treegen: error:") and needle in err and "\n" not in err and "certificate 'sliding'" in err
