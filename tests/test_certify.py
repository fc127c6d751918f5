"""treegen certify: closed-loop certificates, their counterexamples, falsification, and bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from treegen import tree as tree_mod
from treegen.certify import CertifyConfig, run_certify
from treegen.certify.model import Plant, lqr
from treegen.certify.pieces import linear_controller, tree_pieces
from treegen.certify.reach import reach
from treegen import resources
from treegen.certify.spec import DEFAULT_SPEC_NAME, load_spec
from treegen.cli import main

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "certify"
FAST = DATA / "fast.toml"
DEFAULT_TREE = ROOT / "generated" / "tree.json"
AFFINE = DATA / "affine-lqr.json"


@pytest.fixture(scope="module")
def plant():
    return Plant.build()


def _cert(report, name):
    return next(c for c in report["certificates"] if c["name"] == name)


def test_lqr_law_certified_invariant_holding_the_reset_box_and_not_falsified(tmp_path):
    report = run_certify(CertifyConfig(spec=FAST, report=tmp_path / "r.json"), emit=lambda s: None)
    inv = _cert(report, "invariant-ellipsoid")
    assert inv["certified"] and inv["verdict"] == "proved" and inv["contains_reset_box"]
    assert inv["falsification"]["failures"] == 0 and inv["falsification"]["evaluations"] >= 40
    assert inv["set"]["r"] > inv["scale_range"]["r_holding_the_box"]  # the bisection grew the set
    assert "NOT proved" in inv["assumed"] and inv["disturbance"]["status"].startswith("estimated")
    assert _cert(report, "reach-kick")["certified"]
    saved = json.loads((tmp_path / "r.json").read_text())
    assert saved["format"] == "treegen.certify" and saved["version"] == 1 and "schema" in saved
    assert saved["plant"]["provenance"]["integrator"] == "RK4"


def test_default_tree_invariant_refuted_by_a_replayed_counterexample():
    report = run_certify(CertifyConfig(spec=FAST, tree=DEFAULT_TREE), emit=lambda s: None)
    inv = _cert(report, "invariant-ellipsoid")
    assert inv["verdict"] == "refuted" and not inv["certified"]
    cex = inv["counterexample"]
    t = tree_mod.load(DEFAULT_TREE)
    x = np.array(cex["state"])
    assert cex["state_gauge"] <= 1.0 and cex["linear_successor_gauge"] > 1.0
    assert t.predict(x[None, :])[0] == cex["force"]
    E = inv["set"]
    # the replay is real: recompute the linear successor and its gauge from the report's own model
    p = Plant.build()
    y = p.linear_step(x, cex["force"])[0] + np.array(cex["w"])
    d = y - np.array(E["center"])
    assert np.sqrt(d @ np.array(E["P"]) @ d / E["r"]) == pytest.approx(cex["linear_successor_gauge"], rel=1e-9)
    assert "mujoco_successor_gauge" in cex
    kick = _cert(report, "reach-kick")
    assert not kick["certified"]


def test_affine_leaf_tree_certified_with_the_kick(tmp_path):
    report = run_certify(CertifyConfig(spec=FAST, tree=AFFINE), emit=lambda s: None)
    inv, kick = _cert(report, "invariant-ellipsoid"), _cert(report, "reach-kick")
    assert inv["certified"] and kick["certified"]
    statuses = {(p["leaf"], p["part"]): p["status"] for p in inv["pieces"]}
    assert statuses[(3, "linear")] == "proved" and statuses[(2, "constant")] == "empty"


def test_pieces_cover_every_leaf_and_reproduce_the_force():
    rng = np.random.default_rng(0)
    for path in (DEFAULT_TREE, AFFINE):
        t = tree_mod.load(path)
        pieces = tree_pieces(t)
        X = rng.uniform([-1, -0.2, -2, -3], [1, 0.2, 2, 3], size=(3000, 4))
        X[:500] *= 1e-3  # near the splits at the rest state
        leaves, force = t.apply(X), t.predict(X)
        for x, leaf, u in zip(X, leaves, force):
            ok = [p for p in pieces if p.leaf == leaf and np.all(p.H @ x <= p.g)]
            assert ok, (path, x)
            assert any(abs(p.k @ x + p.b - u) <= p.u_err + 1e-12 for p in ok)


def test_pieces_cover_states_on_the_float32_split_bounds():
    """A state whose feature lands exactly on float32_le_bound(t), or one float64 step past it, is in its leaf's piece."""
    t = tree_mod.load(DEFAULT_TREE)
    pieces = tree_pieces(t)
    rng = np.random.default_rng(5)
    checked = 0
    for nd in t.nodes:
        if nd.is_leaf:
            continue
        f = t.features[nd.feature]
        bound = tree_mod.float32_le_bound(nd.threshold)
        for v in (bound, np.nextafter(bound, np.inf), np.nextafter(bound, -np.inf)):
            x = rng.uniform(-0.05, 0.05, size=4)
            i, c = f.terms[-1]  # solve the last term so the float64 feature value is v (checked below)
            x[i] = 0.0
            rest = tree_mod.feature_values((f,), x[None, :])[0, 0]
            x[i] = (v - rest) / c
            if tree_mod.feature_values((f,), x[None, :])[0, 0] != v:
                continue
            leaf = int(t.apply(x[None, :])[0])
            assert any(p.leaf == leaf and np.all(p.H @ x <= p.g) for p in pieces), (nd.id, v)
            checked += 1
    assert checked > 100


def test_reach_tube_holds_sampled_trajectories(plant):
    K, _ = lqr(plant)
    ctrl = linear_controller(K)
    lo, hi = np.full(4, -0.01), np.full(4, 0.01)
    hi[3], lo[3] = 0.41, 0.39
    res = reach(ctrl, plant, lo, hi, 20, 0.2, 2.0, 200, np.random.default_rng(1))
    assert res.verdict == "proved"
    rng = np.random.default_rng(2)
    X = rng.uniform(lo, hi, size=(500, 4))
    for k in range(20):
        W = np.array(res.disturbance[k])
        X = plant.linear_step(X, ctrl.act(X)) + rng.uniform(-W, W, size=X.shape)
        h = np.array(res.hull[k])
        assert np.all(X >= h[:, 0]) and np.all(X <= h[:, 1])


def test_budget_gives_unknown_budget_not_a_hang(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text('[falsification]\nevaluations = 0\n'
                    '[[certificate]]\nname = "r"\nkind = "reach"\nsteps = 2000\nseconds = 0.5\nexpect = "unknown"\n'
                    '[[certificate]]\nname = "i"\nkind = "invariant"\nseconds = 0.01\nexpect = "unknown"\n')
    report = run_certify(CertifyConfig(spec=spec, tree=AFFINE), emit=lambda s: None)
    r, i = report["certificates"]
    assert r["verdict"] == "unknown (budget)" and r["seconds"] < 10 and r["ok"]
    assert i["verdict"] == "unknown (budget)" and not i["certified"] and i["ok"]


def test_default_spec_file_loads():
    spec = load_spec(None)
    assert spec.path == resources.spec_file(DEFAULT_SPEC_NAME) and [c.name for c in spec.certificates] == [
        "invariant-ellipsoid", "reach-reset", "reach-kick"]
    gen = load_spec(ROOT / "verify" / "certify-generated.toml")
    assert {c.expect for c in gen.certificates} <= {"certified", "refuted", "unknown"}


@pytest.mark.parametrize("text, needle", [
    ("[[certificate]\n", "not valid TOML"),
    ('[[certificate]]\nname = "a"\nkind = "loop"\n', "kind"),
    ('[[certificate]]\nname = "a"\nkind = "reach"\nstep = 3\n', "unknown key 'step'"),
    ('[[certificate]]\nname = "a"\nkind = "reach"\nbox = { x = [-0.1, 0.1], theta = [-0.3, 0.3], x_dot = [0, 0], '
     'theta_dot = [0, 0] }\n', "does not fit the plant"),
    ('[[certificate]]\nname = "a"\nkind = "reach"\nbox = { x = [-0.1, 0.1] }\n', "missing 'theta'"),
    ('[model]\nsafety_factor = 0.5\n[[certificate]]\nname = "a"\nkind = "reach"\n', "safety_factor"),
    ('seed = 0\n', "at least one [[certificate]]"),
])
def test_bad_spec_is_one_line_exit_2(tmp_path, capsys, text, needle):
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    assert main(["certify", "--lqr", "--spec", str(spec)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("treegen: error:") and needle in err and "\n" not in err


def test_tree_with_other_inputs_is_refused(tmp_path, capsys):
    t = tree_mod.load(DEFAULT_TREE)
    d = t.to_dict()
    d["inputs"] = ["a", "b", "c", "d"]
    for f in d["features"]:
        for term in f["terms"]:
            term["input"] = "abcd"[["x", "theta", "x_dot", "theta_dot"].index(term["input"])]
    bad = tmp_path / "t.json"
    bad.write_bytes(tree_mod.canonical_json(d))
    assert main(["certify", str(bad), "--spec", str(FAST)]) == 2
    assert "not the plant's" in capsys.readouterr().err
    assert main(["certify", "--spec", str(FAST)]) == 2  # neither a tree nor --lqr


@pytest.mark.slow
@pytest.mark.parametrize("args", [["--lqr"], [str(AFFINE)]])
def test_shipped_certificates_not_falsified(tmp_path, args):
    """The full default spec: every certificate of the LQR law and the affine tree holds, and CMA-ES on its fixed
    budget finds no MuJoCo run that leaves a certified set."""
    report = run_certify(CertifyConfig(spec=None, tree=None if args == ["--lqr"] else AFFINE), emit=lambda s: None)
    for c in report["certificates"]:
        assert c["certified"], c["name"]
        assert c["falsification"]["failures"] == 0


def test_lqr_as_a_one_leaf_affine_tree_matches_the_law():
    """The same law through the tree file (tree v2, one affine leaf) and through --lqr: the same certificates."""
    a = run_certify(CertifyConfig(spec=FAST, tree=DATA / "lqr-1leaf.json"), emit=lambda s: None)
    b = run_certify(CertifyConfig(spec=FAST), emit=lambda s: None)
    for ca, cb in zip(a["certificates"], b["certificates"]):
        assert ca["verdict"] == cb["verdict"] and ca["certified"] == cb["certified"]
    assert _cert(a, "invariant-ellipsoid")["set"]["r"] == pytest.approx(_cert(b, "invariant-ellipsoid")["set"]["r"],
                                                                         rel=1e-6)


def test_report_is_deterministic_but_for_timings(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(FAST.read_text().replace("bisection_steps = 2", "bisection_steps = 1"))

    def strip(obj):
        if isinstance(obj, dict):
            return {k: strip(v) for k, v in obj.items() if k not in ("seconds", "cpu_seconds")}
        return [strip(v) for v in obj] if isinstance(obj, list) else obj

    for out in ("a.json", "b.json"):
        run_certify(CertifyConfig(spec=spec, tree=AFFINE, report=tmp_path / out), emit=lambda s: None)
    a, b = (json.loads((tmp_path / f).read_text()) for f in ("a.json", "b.json"))
    assert strip(a) == strip(b)
