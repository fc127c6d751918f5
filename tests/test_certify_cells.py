"""Cell abstraction in switching coordinates (treegen/certify/plant_cells.py): its enclosures hold every float
successor, the coordinate inverse is enclosed, the CartPole certificate's result is pinned, and bad cell keys."""

from __future__ import annotations

import json
import tomllib
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from treegen import plants
from treegen import tree as tree_mod
from treegen.certify.plant_cells import CellAbstraction, Grid, switching_coordinates
from treegen.certify.plant_reach import Closed
from treegen.certify.tree_boxes import BoxTree
from treegen.cli import main

ROOT = Path(__file__).resolve().parents[1]
CP_TREE = ROOT / "verify" / "trees" / "cartpole.json"
CP_SPEC = ROOT / "verify" / "certify-cartpole.toml"
RESET = (np.full(4, -0.05), np.full(4, 0.05))


def _cells_cert() -> dict:
    return next(c for c in tomllib.loads(CP_SPEC.read_text())["certificate"] if c.get("sets") == "cells")


def _abstraction():
    plant = plants.get("CartPole-v1")
    closed = Closed(plant.dynamics, BoxTree(tree_mod.load(CP_TREE), plant.action.n))
    coords, meta = switching_coordinates(closed, plant)
    grid = Grid(np.zeros(4), np.array(_cells_cert()["cell_widths"]))
    return plant, closed, coords, meta, CellAbstraction(closed, plant, coords, grid)


def test_every_float_successor_is_in_its_cells_image_and_a_marked_cell():
    """Float states sampled in cells met from the reset box and one step on: env.step's successor lies in the
    image box of the piece holding it (under the tree's own action), and in a cell that image marks."""
    plant, closed, coords, _, ab = _abstraction()
    rng = np.random.default_rng(3)
    keys = ab.start_keys(*RESET, limit=10**6)
    assert len(keys) > 100
    keys = rng.choice(keys, size=30, replace=False)
    k = ab.grid.index(keys, 4)
    clo, chi = ab.grid.box(k)
    checked = 0
    for i in range(len(keys)):
        plo, phi, leaf = ab.pieces(clo[i: i + 1], chi[i: i + 1])
        ilo, ihi = ab.images(plo, phi, leaf)
        marked = set(ab.grid.meeting(ilo, ihi, 10**6).tolist())
        z = rng.uniform(clo[i], chi[i], size=(200, 4))
        X = z @ coords.ti_m.T
        zx = X @ coords.T.T
        inside = np.all((zx >= clo[i] + 1e-9) & (zx <= chi[i] - 1e-9), axis=1)
        X = X[inside]
        a = closed.tree.float_action(closed.dyn.float_observe(X))
        Y = closed.dyn.float_step(X, a) @ coords.T.T
        Zx = X @ coords.T.T
        values = np.array([closed.tree.tree.nodes[j].value for j in closed.tree.leaf_ids])[leaf]
        for x, y, act in zip(Zx, Y, a):
            hold = np.all((plo <= x + 1e-12) & (x - 1e-12 <= phi), axis=1)
            hold &= values == act
            assert hold.any()
            tol = 1e-9 * (1 + np.abs(y))
            ok = hold & np.all((ilo - tol <= y) & (y <= ihi + tol), axis=1)
            assert ok.any(), (x, y, act)
            cell = ab.grid.keys(np.floor(y / ab.grid.h).astype(np.int64)[None, :])[0]
            assert cell in marked
            checked += 1
    assert checked > 2500


def test_the_coordinate_inverse_is_enclosed_exactly():
    """Every entry of T's exact inverse (Fractions, Gauss-Jordan) is within ti_m +- ti_r."""
    _, _, coords, meta, _ = _abstraction()
    T = [[Fraction(v) for v in row] for row in coords.T.tolist()]
    n = len(T)
    M = [row + [Fraction(int(i == j)) for j in range(n)] for i, row in enumerate(T)]
    for c in range(n):
        p = max(range(c, n), key=lambda r: abs(M[r][c]))
        M[c], M[p] = M[p], M[c]
        M[c] = [v / M[c][c] for v in M[c]]
        for r in range(n):
            if r != c and M[r][c]:
                M[r] = [a - M[r][c] * b for a, b in zip(M[r], M[c])]
    for i in range(n):
        for j in range(n):
            exact = M[i][n + j]
            assert abs(exact - Fraction(coords.ti_m[i, j])) <= Fraction(coords.ti_r[i, j])
    # the committed tree's sliding dynamics: the real poles its surface was placed at, so the box norm is below 1
    assert [p for p, _ in meta["sliding_poles"]] == pytest.approx([0.995, 0.96, 0.8], abs=1e-9)
    assert all(q == 0 for _, q in meta["sliding_poles"]) and meta["box_norm"] < 1


def _cut_spec(tmp_path, horizon: int) -> Path:
    """The committed cells certificate alone, cut to `horizon` steps, without Gymnasium (the slow test runs it)."""
    text = CP_SPEC.read_text()
    cert = text[text.index('[[certificate]]\nname = "balance-cells-5"'):].replace("horizon = 5",
                                                                                    f"horizon = {horizon}")
    head = text[: text.index("[[certificate]]")].replace("evaluations = 60", "evaluations = 0")
    spec = tmp_path / "spec.toml"
    spec.write_text(head.replace("samples = 200", "samples = 0") + cert)
    return spec


def test_a_tree_the_cells_do_not_read_is_unknown_not_an_error(tmp_path, capsys):
    one_leaf = json.loads(CP_TREE.read_text())
    one_leaf["nodes"] = [{"id": 0, "samples": 1, "value": 1.0}]
    t = tmp_path / "leaf.json"
    t.write_text(json.dumps(one_leaf))
    report = tmp_path / "r.json"
    assert main(["certify", str(t), "--spec", str(_cut_spec(tmp_path, 2)), "--report", str(report)]) == 1
    c = json.loads(report.read_text())["certificates"][0]
    assert c["outcome"] == "unknown" and c["cells"]["verdict"] == "not applicable"
    assert "no switching function" in c["cells"]["why"] and "[EXPECTED CERTIFIED]" in capsys.readouterr().out


def test_the_cells_certificate_first_steps_are_pinned(tmp_path, capsys):
    """The committed cells certificate cut to 3 steps: certified, with its exact counted work (cell images)."""
    spec = _cut_spec(tmp_path, 3)
    report = tmp_path / "r.json"
    assert main(["certify", str(CP_TREE), "--spec", str(spec), "--report", str(report)]) == 0
    c = json.loads(report.read_text())["certificates"][0]
    assert c["outcome"] == "certified" and c["fractions"]["proved"] == 1.0 and c["sets"] == "cells"
    assert c["cells"]["steps_proved_safe"] == 3 and c["cells"]["verdict"] == "safe"
    assert (c["cells"]["start_cells"], c["cells"]["cells"], c["cells"]["cell_images"]) == PINNED_3
    assert "balance-cells-5: certified" in capsys.readouterr().out


PINNED_3 = (768, 10402, 10562)  # (start cells, most cells in a step, cell images) of the 3-step run


@pytest.mark.parametrize("change,needle", [
    ({"cell_widths = [0.5, 0.125, 0.125, 0.03125]": "cell_widths = [0.5, 0.1, 0.125, 0.03125]"}, "powers of two"),
    ({"cell_widths = [0.5, 0.125, 0.125, 0.03125]": "cell_widths = [0.5, 0.125]"}, "powers of two"),
    ({'sets = "cells"': 'sets = "cells"\ngoal = { theta = [-0.1, 0.1] }'}, "cells prove safety only"),
    ({'sets = "cells"': 'sets = "boxes"'}, 'need sets = "cells"'),
])
def test_bad_cell_keys_are_one_line_exit_2(tmp_path, capsys, change, needle):
    text = CP_SPEC.read_text()
    for old, new in change.items():
        assert old in text
        text = text.replace(old, new)
    spec = tmp_path / "spec.toml"
    spec.write_text(text)
    assert main(["certify", str(CP_TREE), "--spec", str(spec)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("treegen: error:") and needle in err and "\n" not in err


@pytest.mark.slow
def test_the_proved_steps_hold_in_gymnasium(tmp_path):
    """The committed spec reruns to its expectations; then 300 starts in the reset box (its 16 corners first) run
    in Gymnasium's own env.step: none leaves the safe set in the proved 5 steps (nor in 500)."""
    from treegen.certify.plant_run import gym_states

    report = tmp_path / "r.json"
    assert main(["certify", str(CP_TREE), "--spec", str(CP_SPEC), "--report", str(report)]) == 0
    assert all(c["ok"] for c in json.loads(report.read_text())["certificates"])
    plant, closed, *_ = _abstraction()
    rng = np.random.default_rng(11)
    corners = np.array(np.meshgrid(*[[-0.05, 0.05]] * 4)).reshape(4, -1).T
    X0 = np.vstack([corners, rng.uniform(-0.05, 0.05, size=(284, 4))])
    env = plant.make_env()
    worst = 0.0
    for x0 in X0:
        S = np.array(gym_states(plant, closed, x0, 500, env))
        assert len(S) == 501
        g = np.max(np.abs(S[:, [0, 2]]) / [2.4, 0.20943951023931953], axis=1)
        assert g[:6].max() <= 1 and g.max() <= 1
        worst = max(worst, float(g.max()))
    assert worst < 0.5
