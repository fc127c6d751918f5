"""Certificates across plants: the analytic equations against env.step bit for bit, their interval enclosures, the
reach-avoid and invariant certificates, the Gymnasium falsifier beside them, and bad input."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from treegen import plants
from treegen import tree as tree_mod
from treegen.certify.arith import INTERVAL
from treegen.certify.interval import Interval, cos_wide, sin_wide
from treegen.cli import main
from treegen.plants.dynamics import FloatOps

ROOT = Path(__file__).resolve().parents[1]
ANALYTIC = ("Pendulum-v1", "MountainCarContinuous-v0", "CartPole-v1", "Acrobot-v1")
MC_TREE = ROOT / "verify" / "trees" / "mountain_car.json"
MC_SPEC = ROOT / "verify" / "certify-mountaincar.toml"


def _random_state(plant, rng):
    d = plant.dynamics
    lo, hi = np.maximum(d.state_low, -12.0), np.minimum(d.state_high, 12.0)
    return rng.uniform(lo, hi)


@pytest.mark.parametrize("pid", ANALYTIC)
@pytest.mark.parametrize("seed", range(4))
def test_the_equations_are_env_step_bit_for_bit(pid, seed):
    plant = plants.get(pid)
    d = plant.dynamics
    env = plant.make_env()
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for i in range(150):
        s = _random_state(plant, rng)
        f32 = pid == "MountainCarContinuous-v0" and i % 2 == 0  # after a step the car's state is float32
        env.state = np.array(s, dtype=np.float32 if f32 else np.float64)
        if plant.action.is_discrete:
            a = int(rng.integers(plant.action.n))
            obs = env.step(a)[0]
        else:
            a = float(np.float32(rng.uniform(-1.5, 1.5) * plant.action.high[0]))  # also beyond the bounds
            obs = env.step(np.array([a], dtype=np.float32))[0]
        ops = FloatOps(state_f32=f32)
        start = np.array(np.array(s, dtype=np.float32 if f32 else np.float64), dtype=np.float64)
        got = d.step(tuple(np.array([v]) for v in start), np.array([a]), ops)
        got = np.array([np.asarray(v, dtype=np.float64).reshape(-1)[0] for v in got])
        want = np.array(env.state, dtype=np.float64)
        assert got.tobytes() == want.tobytes(), (pid, s, a, got - want)
        seen = d.observe(tuple(np.array([v]) for v in got), ops)
        assert np.array([np.asarray(v).reshape(-1)[0] for v in seen]).tobytes() == obs.astype(np.float64).tobytes()


@pytest.mark.parametrize("pid", ANALYTIC)
def test_the_interval_step_holds_every_float_step(pid):
    plant = plants.get(pid)
    d = plant.dynamics
    rng = np.random.default_rng(1)
    n = 500
    lo0, hi0 = np.maximum(d.state_low, -7.0), np.minimum(d.state_high, 7.0)
    c = rng.uniform(lo0, hi0, (n, d.dim))
    w = rng.uniform(0, 0.03, (n, d.dim)) * (hi0 - lo0)
    lo, hi = np.maximum(c - w, lo0), np.minimum(c + w, hi0)
    if plant.action.is_discrete:
        alo = rng.integers(0, plant.action.n, n)
        ahi = np.minimum(alo + rng.integers(0, 2, n), plant.action.n - 1)
    else:
        alo = rng.uniform(-1.2, 1.2, n) * plant.action.high[0]
        ahi = alo + rng.uniform(0, 0.3, n)
    box = tuple(Interval(lo[:, j], hi[:, j]) for j in range(d.dim))
    nxt = d.step(box, Interval(alo.astype(float), ahi.astype(float)), INTERVAL)
    obs = d.observe(box, INTERVAL)
    for _ in range(10):
        x = rng.uniform(lo, hi)
        a = rng.integers(alo, ahi + 1) if plant.action.is_discrete else np.clip(
            rng.uniform(alo, ahi).astype(np.float32).astype(float), alo, ahi)
        for f32 in (True, False):
            xs = np.clip(x.astype(np.float32).astype(float), lo, hi) if f32 else x
            y = d.step(tuple(xs[:, j] for j in range(d.dim)), a, FloatOps(state_f32=f32))
            o = d.observe(tuple(xs[:, j] for j in range(d.dim)), FloatOps(state_f32=f32))
            for iv, v in list(zip(nxt, y)) + list(zip(obs, o)):
                assert np.all((iv.lo <= v) & (v <= iv.hi))


def test_sin_and_cos_of_any_interval_hold_the_library_values():
    rng = np.random.default_rng(2)
    a = rng.uniform(-40, 40, 4000)
    b = a + rng.uniform(0, 3, 4000) ** 3
    S, C = sin_wide(Interval(a, b)), cos_wide(Interval(a, b))
    for t in np.linspace(0, 1, 33):
        x = a + t * (b - a)
        assert np.all((S.lo <= np.sin(x)) & (np.sin(x) <= S.hi))
        assert np.all((C.lo <= np.cos(x)) & (np.cos(x) <= C.hi))
    assert sin_wide(Interval(1.0, 2.0)).hi == 1.0 and cos_wide(Interval(3.0, 3.3)).lo == -1.0


def test_every_analytic_plant_has_dynamics_and_the_mujoco_ones_have_none():
    for pid in ANALYTIC:
        assert plants.get(pid).dynamics is not None
    assert plants.get("InvertedPendulum-v5").dynamics is None


def _mc_spec(tmp_path, **changes):
    text = MC_SPEC.read_text()
    for old, new in changes.items():
        assert old in text
        text = text.replace(old, new)
    p = tmp_path / "spec.toml"
    p.write_text(text)
    return p


def test_mountain_car_certificate_short(tmp_path, capsys):
    """A slice of the start set, proved; the report says what the proof rests on."""
    spec = _mc_spec(tmp_path, **{"start = { position = [-0.6, -0.4]": "start = { position = [-0.5, -0.49]",
                                 "initial_splits = 6": "initial_splits = 2", "evaluations = 60": "evaluations = 6",
                                 "samples = 200 ": "samples = 20 "})
    report = tmp_path / "r.json"
    assert main(["certify", str(MC_TREE), "--spec", str(spec), "--report", str(report)]) == 0
    out = capsys.readouterr().out
    assert "reach-flag: certified" in out and "proved: analytic equations, interval arithmetic" in out
    r = json.loads(report.read_text())
    c = r["certificates"][0]
    assert c["fractions"]["proved"] == 1.0 and c["outcome"] == "certified" and c["ok"]
    assert "interval arithmetic" in c["rests_on"] and c["falsification"]["failures_in_proved"] == 0


def test_the_mountain_car_start_set_reaches_the_flag_in_gymnasium():
    """Independent of the certificate's own checks: Gymnasium's own env, its reset set's ends and 60 starts between
    them (another seed), under the committed tree, reach x >= 0.45 within 999 steps, as reach-flag proves."""
    import gymnasium as gym

    tree = tree_mod.load(MC_TREE)
    env = gym.make("MountainCarContinuous-v0").unwrapped
    env.reset(seed=0)
    starts = np.concatenate([[-0.6, -0.4], np.random.default_rng(30_000_000).uniform(-0.6, -0.4, 60)])
    for x0 in starts:
        env.state = np.array([x0, 0.0])
        obs = env.state.astype(np.float32)
        for step in range(999):
            obs, _, terminated, _, _ = env.step(np.asarray(tree.predict(obs[None].astype(np.float64))[0],
                                                           dtype=np.float32).reshape(1))
            if terminated:
                break
        assert terminated and obs[0] >= 0.45, (x0, step)


def test_a_wrong_proof_is_caught_by_gymnasium(tmp_path, monkeypatch, capsys):
    """Equations with three times the engine power prove the flag within 60 steps; Gymnasium's real car needs
    about 80: the falsifier and the sampling must find it and the certificate must fail, loudly."""
    from treegen.plants import mountain_car

    real = mountain_car.PLANT.dynamics
    strong_power = mountain_car.POWER32 * 3

    def strong(state, action, ops, _step=mountain_car.step):
        saved = mountain_car.POWER32
        mountain_car.POWER32 = strong_power
        try:
            return _step(state, action, ops)
        finally:
            mountain_car.POWER32 = saved

    wrong = replace(real, step=strong)
    monkeypatch.setattr(mountain_car, "PLANT", replace(mountain_car.PLANT, dynamics=wrong))
    spec = _mc_spec(tmp_path, **{"horizon = 999": "horizon = 60", "start = { position = [-0.6, -0.4]":
                                 "start = { position = [-0.5, -0.49]", "initial_splits = 6": "initial_splits = 2",
                                 "evaluations = 60": "evaluations = 8", "samples = 200 ": "samples = 20 "})
    assert main(["certify", str(MC_TREE), "--spec", str(spec)]) == 1
    out = capsys.readouterr().out
    assert "reach-flag: falsified" in out and "[EXPECTED CERTIFIED]" in out


@pytest.mark.parametrize("change,needle", [
    ({"start = { position = [-0.6, -0.4]": "start = { position = [-1.6, -0.4]"}, "outside the plant's range"),
    ({"horizon = 999": "horizon = 0"}, "horizon: 0 is outside"),
    ({"horizon = 999": "horizon = 100000"}, "horizon: 100000 is outside"),
    ({"goal = { position = [0.45, 0.6000001]": "goal = { position = [0.45, 0.4]"}, "empty interval"),
    ({"goal = { position = [0.45, 0.6000001]": "goal = { position = [0.7, 0.8]"}, "does not meet the safe set"),
    ({'plant = "MountainCarContinuous-v0"': 'plant = "Swimmer-v5"'}, "has no analytic dynamics"),
    ({'plant = "MountainCarContinuous-v0"': 'plant = "NoSuchPlant-v0"'}, "unknown plant"),
    ({"max_splits = 3": "max_splits = 3\nmystery = 1"}, "unknown key 'mystery'"),
    ({"budget = 20000": "seconds = 30"}, "budgets count work, not time"),
    ({"budget = 20000": "budget = 500"}, "too long for the budget"),
    ({"max_splits = 3": 'max_splits = 3\nsets = "polytopes"'}, "is not one of boxes, zonotopes"),
    ({"max_splits = 3": "max_splits = 3\nreuse = true"}, "proof reuse needs sets"),
    ({"max_splits = 3": "max_splits = 3\nreuse_region = { position = [-1.2, 0.6] }"}, "needs reuse = true"),
    ({"max_splits = 3": 'max_splits = 3\nsets = "zonotopes"\nreuse = true\nreuse_region = { position = [-0.5, 0.6] }'},
     "reuse_region: the reuse region must hold the start set"),
])
def test_bad_plant_spec_is_one_line_exit_2(tmp_path, capsys, change, needle):
    spec = _mc_spec(tmp_path, **change)
    assert main(["certify", str(MC_TREE), "--spec", str(spec)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("treegen: error:") and needle in err and "\n" not in err


def test_a_tree_for_another_plant_is_refused(tmp_path, capsys):
    assert main(["certify", str(ROOT / "verify" / "trees" / "pendulum.json"), "--spec", str(MC_SPEC)]) == 2
    assert "not MountainCarContinuous-v0's observation" in capsys.readouterr().err


def test_an_empty_start_set_is_a_warning_not_a_proof(tmp_path, capsys):
    spec = _mc_spec(tmp_path, **{"start = { position = [-0.6, -0.4]": "start = { position = [-0.4, -0.6]"})
    with pytest.warns(UserWarning, match="start set is empty"):
        assert main(["certify", str(MC_TREE), "--spec", str(spec)]) == 1
    assert "unknown - empty start set" in capsys.readouterr().out


def test_the_plant_flag_overrides_the_spec(tmp_path, capsys):
    assert main(["certify", str(MC_TREE), "--spec", str(MC_SPEC), "--plant", "Swimmer-v5"]) == 2
    assert "has no analytic dynamics" in capsys.readouterr().err


def test_the_committed_trees_are_what_the_script_makes(tmp_path, monkeypatch):
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_trees", ROOT / "examples" / "certify_plants" / "make_trees.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    monkeypatch.setattr(mod, "OUT", tmp_path)
    mod.main()
    for name in ("mountain_car", "pendulum", "cartpole"):
        assert (tmp_path / f"{name}.json").read_bytes() == (ROOT / "verify" / "trees" / f"{name}.json").read_bytes()
        assert len(tree_mod.load(tmp_path / f"{name}.json").leaves) <= 8


@pytest.mark.slow
@pytest.mark.parametrize("spec", ["certify-mountaincar.toml", "certify-pendulum.toml", "certify-cartpole.toml"])
def test_each_committed_plant_certificate_matches_its_expect(spec, tmp_path):
    import tomllib

    data = tomllib.loads((ROOT / "verify" / spec).read_text())
    tree = {"MountainCarContinuous-v0": "mountain_car", "Pendulum-v1": "pendulum", "CartPole-v1": "cartpole"}
    t = ROOT / "verify" / "trees" / f"{tree[data['plant']]}.json"
    report = tmp_path / "r.json"
    assert main(["certify", str(t), "--spec", str(ROOT / "verify" / spec), "--report", str(report)]) == 0
    assert all(c["ok"] for c in json.loads(report.read_text())["certificates"])
    assert math.isfinite(json.loads(report.read_text())["seconds"])


def test_the_certificate_figure_renders_headless(tmp_path, monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "Agg")
    from treegen.report.certificate_plot import certificate_figure, save_certificate_figure

    spec = _mc_spec(tmp_path, **{"start = { position = [-0.6, -0.4]": "start = { position = [-0.5, -0.48]",
                                 "initial_splits = 6": "initial_splits = 2", "evaluations = 60": "evaluations = 4",
                                 "samples = 200 ": "samples = 10 "})
    report = tmp_path / "r.json"
    assert main(["certify", str(MC_TREE), "--spec", str(spec), "--report", str(report)]) == 0
    r = json.loads(report.read_text())
    fig = certificate_figure(r)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "position" and len(ax.patches) >= 4 and len(ax.lines) >= 3
    png, svg = save_certificate_figure(r, tmp_path / "mc")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and svg.stat().st_size > 1000
    with pytest.raises(ValueError):
        certificate_figure(r, "no-such-certificate")


@pytest.mark.parametrize("pid,tree,lo,hi,steps", [
    ("Pendulum-v1", "pendulum", [2.0, 0.2], [2.02, 0.22], 60),
    ("Pendulum-v1", "pendulum", [-0.5, 2.0], [-0.45, 2.1], 20),
    ("CartPole-v1", "cartpole", [-0.01] * 4, [0.01] * 4, 6),
])
def test_every_float_trajectory_stays_in_the_zonotope_sets(pid, tree, lo, hi, steps):
    """The zonotope step (centred forms of the plant's float code) holds every float successor, step after step."""
    from treegen.certify.plant_reach import Closed
    from treegen.certify.plant_zonotope import Zonos, split_wide, successors
    from treegen.certify.tree_boxes import BoxTree

    plant = plants.get(pid)
    closed = Closed(plant.dynamics, BoxTree(tree_mod.load(ROOT / "verify" / "trees" / f"{tree}.json"),
                                            plant.action.n))
    lo, hi = np.array(lo), np.array(hi)
    X = np.vstack([lo, hi, np.random.default_rng(0).uniform(lo, hi, size=(400, len(lo)))])
    Z = Zonos.of_boxes(lo[None], hi[None], np.zeros(1, dtype=np.int64), 2 * len(lo) + 2)
    scale = np.ones(len(lo))
    for k in range(steps):
        X = closed.dyn.float_step(X, closed.tree.float_action(closed.dyn.float_observe(X)))
        Z = split_wide(Z, np.any(Z.hi - Z.lo > 0.05, axis=1), scale)
        Z, bad = successors(closed, Z, Z.G.shape[2], 2, scale, 0.5 if plant.action.is_discrete else 0.08)
        assert not bad.any() and len(Z) < 1000
        inside = np.zeros(len(X), dtype=bool)
        for i in range(len(Z)):
            inside |= np.all((X >= Z.lo[i]) & (X <= Z.hi[i]), axis=1)
        assert inside.all(), (pid, k)


def test_a_reach_result_is_the_same_under_any_load(tmp_path):
    """Budgets count work: two runs (one with the CPU busy) give the same proved, refuted and unknown boxes."""
    import threading

    spec = _mc_spec(tmp_path, **{"start = { position = [-0.6, -0.4]": "start = { position = [-0.5, -0.49]",
                                 "initial_splits = 6": "initial_splits = 2", "budget = 20000": "budget = 1500",
                                 "evaluations = 60": "evaluations = 0", "samples = 200 ": "samples = 0 "})
    reports = []
    for busy in (False, True):
        stop = threading.Event()
        spinner = threading.Thread(target=lambda: [None for _ in iter(stop.is_set, True)]) if busy else None
        if spinner:
            spinner.start()
        try:
            out = tmp_path / f"r{busy}.json"
            main(["certify", str(MC_TREE), "--spec", str(spec), "--report", str(out)])
            c = json.loads(out.read_text())["certificates"][0]
            reports.append({k: c[k] for k in ("fractions", "proved_box_list", "unknown_boxes", "boxes_propagated")})
        finally:
            stop.set()
            if spinner:
                spinner.join()
    assert reports[0] == reports[1] and reports[0]["boxes_propagated"] <= 1500 + 64


PENDULUM_SLICE = """plant = "Pendulum-v1"
[falsification]
evaluations = 4
samples = 10
[[certificate]]
name = "slice"
kind = "reach-avoid"
start = { theta = [2.0, 2.04], theta_dot = [0.2, 0.24] }
goal = { theta = [-0.3, 0.3], theta_dot = [-2.0, 2.0] }
horizon = 100
sets = "zonotopes"
max_width = 0.01
budget = 5000
"""


@pytest.mark.parametrize("extra,code", [("", 0), ("expect_proved = 0.5\n", 1)])
def test_a_zonotope_certificate_and_its_exact_expectation(tmp_path, capsys, extra, code):
    """A Pendulum slice swings up, proved by zonotopes; an `expect_proved` it does not meet fails CI."""
    spec = tmp_path / "p.toml"
    spec.write_text(PENDULUM_SLICE + extra)
    report = tmp_path / "r.json"
    assert main(["certify", str(ROOT / "verify" / "trees" / "pendulum.json"), "--spec", str(spec),
                 "--report", str(report)]) == code
    c = json.loads(report.read_text())["certificates"][0]
    assert c["fractions"]["proved"] == 1.0 and c["sets"] == "zonotopes" and c["boxes_propagated"] <= 5000
    assert c["sampling"]["violations"] == 0 and c["ok"] == (code == 0)


def test_the_proof_memo_covers_a_set_only_inside_cells_proved_in_time():
    """A set is done only when every cell it meets is proved within the steps left; pieces finer than the grid
    count once they cover their cell."""
    from treegen.certify.proof_memo import ProofMemo

    memo = ProofMemo([0.0, 0.0], [4.0, 2.0], [2, 1])  # cells 1 x 1
    box = lambda *v: (np.array([v[:2]]), np.array([v[2:]]))
    assert not memo.covers(*box(0.2, 0.2, 0.8, 0.8), 10)[0].any()
    memo.record(np.array([0.0, 0.0]), np.array([1.0, 1.0]), 5)
    inner = box(0.2, 0.2, 0.8, 0.8)
    assert memo.covers(*inner, 10)[0].all() and not memo.covers(*inner, 4)[0].any()
    assert not memo.covers(*box(0.5, 0.5, 1.5, 0.8), 10)[0].any()  # meets an unproved cell
    assert not memo.covers(*box(-0.1, 0.2, 0.8, 0.8), 10)[0].any()  # leaves the grid
    memo.record(np.array([1.0, 0.0]), np.array([1.5, 1.0]), 7)  # half a cell: not yet
    assert not memo.covers(*box(0.5, 0.5, 1.2, 0.8), 10)[0].any()
    memo.record(np.array([1.5, 0.0]), np.array([2.0, 1.0]), 3)
    lo, hi = box(0.5, 0.5, 1.2, 1.0)  # a shared edge counts as inside both cells' closed boxes
    assert memo.covers(lo, hi, 10)[0].all() and memo.steps_over(lo, hi)[0] == 7
    memo.record(np.array([0.3, 0.0]), np.array([1.0, 1.0]), 1)  # not a bisection cell: ignored
    assert memo.recorded == 3


def test_the_proof_memo_reads_few_cell_boxes_as_its_prefix_sums_do(monkeypatch):
    """Boxes meeting few cells are looked up cell by cell: the same answers and steps as the prefix sums give."""
    from treegen.certify import proof_memo

    rng = np.random.default_rng(1)
    memo = proof_memo.ProofMemo([-1.0, -2.0], [1.0, 2.0], [5, 4])
    e0, e1 = memo.edges
    for i, j in rng.integers(0, [len(e0) - 1, len(e1) - 1], size=(300, 2)):
        memo.record(np.array([e0[i], e1[j]]), np.array([e0[i + 1], e1[j + 1]]), int(rng.integers(0, 50)))
    c = rng.uniform(-1.3, 1.3, (500, 2)) * [1, 2]
    w = rng.uniform(0, 0.1, (500, 2))
    answers = []
    for gather in (proof_memo.GATHER, 0):
        monkeypatch.setattr(proof_memo, "GATHER", gather)
        answers.append([memo.covers(c - w, c + w, limit) for limit in (10, 30, 60)])
    for (a, sa), (b, sb) in zip(*answers):
        assert a.any() and (a == b).all() and (sa == sb).all()


def test_a_region_memo_extends_the_start_grid_and_covers_only_proved_cells():
    """Beyond the start box the grid goes on in cells of the start boxes' width; a lemma cell there covers a set
    once proved (a half of one covers its half), and inside the start box the cells are its bisection's."""
    from treegen.certify.proof_memo import ProofMemo, _edges, region_edges

    coarse = [region_edges(0.0, 4.0, 2, 2, 1), region_edges(0.0, 2.0, 1, 0, 0)]  # 1 x 1 boxes, x from -2 to 5
    assert coarse[0].tolist() == [-2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    memo = ProofMemo([0.0, 0.0], [4.0, 2.0], [1, 1], coarse)
    assert np.array_equal(memo.edges[0][4:13], _edges(0.0, 4.0, 3))  # the start box's own bisection midpoints
    box = lambda *v: (np.array([v[:2]]), np.array([v[2:]]))
    memo.record(np.array([-2.0, 0.0]), np.array([-1.0, 1.0]), 4)  # a lemma cell outside the start box
    assert memo.covers(*box(-1.9, 0.1, -1.1, 0.9), 4)[0].all() and not memo.covers(*box(-1.9, 0.1, -1.1, 0.9), 3)[0]
    assert not memo.covers(*box(-1.5, 0.1, -0.5, 0.9), 9)[0].any()  # meets the unproved cell beside it
    assert not memo.covers(*box(-2.5, 0.1, -1.5, 0.9), 9)[0].any()  # leaves the region
    memo.record(np.array([4.0, 1.0]), np.array([4.5, 2.0]), 2)  # half a lemma cell: covers only its own half
    assert memo.covers(*box(4.1, 1.1, 4.4, 1.9), 9)[0].all() and not memo.covers(*box(4.1, 1.1, 4.6, 1.9), 9)[0]
    memo.record(np.array([4.5, 1.0]), np.array([5.0, 2.0]), 6)
    assert memo.covers(*box(4.1, 1.1, 4.6, 1.9), 9)[0].all() and memo.steps_over(*box(4.1, 1.1, 4.6, 1.9))[0] == 6
    memo.record(np.array([4.2, 1.0]), np.array([5.0, 2.0]), 1)  # not a bisection box of the grid: ignored
    assert memo.recorded == 3


def test_a_reuse_region_proves_lemmas_and_reports_only_the_start_set(tmp_path):
    """With a reuse region the strip is still proved; the boxes proved beyond it are counted as lemmas, never as
    the start set's, and the sampled runs (equations and Gymnasium) from the proved boxes break nothing."""
    spec = tmp_path / "p.toml"
    spec.write_text(PENDULUM_STRIP.replace("budget = 5000", "budget = 20000") +
                    "reuse = true\nreuse_region = { theta = [-0.5, 2.5], theta_dot = [-3.0, 3.0] }\n")
    out = tmp_path / "r.json"
    assert main(["certify", str(ROOT / "verify" / "trees" / "pendulum.json"), "--spec", str(spec),
                 "--report", str(out)]) == 0
    c = json.loads(out.read_text())["certificates"][0]
    assert c["fractions"]["proved"] == 1.0 and c["lemmas_proved"] > 0 and c["unknown_boxes_total"] == 0
    assert all(2.0 <= b["theta"][0] and b["theta"][1] <= 2.08 for b in c["proved_box_list"])
    assert c["sampling"]["violations"] == 0 and c["falsification"]["failures_in_proved"] == 0


PENDULUM_STRIP = PENDULUM_SLICE.replace("theta = [2.0, 2.04]", "theta = [2.0, 2.08]") + "initial_splits = 2\n"


def test_proof_reuse_proves_the_same_start_set_with_less_work(tmp_path):
    """With reuse (start boxes nearest the goal first, sets inside proved boxes done) the strip is proved as
    without it, for no more work, and the sampled runs (equations and Gymnasium) from the proved boxes break
    nothing."""
    reports = {}
    for reuse in (False, True):
        spec = tmp_path / f"p{reuse}.toml"
        text = PENDULUM_STRIP.replace("budget = 5000", "budget = 20000")
        if not reuse:  # the Gymnasium checks run on the reused proof only
            text = text.replace("evaluations = 4\nsamples = 10", "evaluations = 0\nsamples = 0")
        spec.write_text(text + ("reuse = true\n" if reuse else ""))
        out = tmp_path / f"r{reuse}.json"
        assert main(["certify", str(ROOT / "verify" / "trees" / "pendulum.json"), "--spec", str(spec),
                     "--report", str(out)]) == 0
        reports[reuse] = json.loads(out.read_text())["certificates"][0]
    plain, reused = reports[False], reports[True]
    assert plain["fractions"]["proved"] == reused["fractions"]["proved"] == 1.0 and reused["reuse"]
    assert reused["boxes_propagated"] <= plain["boxes_propagated"]
    assert reused["sampling"]["violations"] == 0 and reused["falsification"]["failures_in_proved"] == 0


@pytest.mark.slow
def test_the_pendulum_proved_boxes_swing_up_in_gymnasium(tmp_path):
    """Independent of the certificate's own checks: 300 starts drawn uniformly over the committed spec's proved
    boxes (another seed), each run in Gymnasium's env.step, are all in `top` within 200 steps, never unsafe."""
    from treegen.certify import plant_spec
    from treegen.certify.plant_invariant import Ellipsoid
    from treegen.certify.plant_reach import Closed, SetBox
    from treegen.certify.plant_run import _inside_any, _score, gym_states
    from treegen.certify.tree_boxes import BoxTree
    import tomllib

    path = ROOT / "verify" / "certify-pendulum.toml"
    report = tmp_path / "r.json"
    assert main(["certify", str(ROOT / "verify" / "trees" / "pendulum.json"), "--spec", str(path),
                 "--report", str(report)]) == 0
    r = json.loads(report.read_text())
    swing = next(c for c in r["certificates"] if c["name"] == "swing-up")
    assert swing["proved_boxes"] == len(swing["proved_box_list"])  # every proved box is listed
    names = ("theta", "theta_dot")
    lo = np.array([[b[n][0] for n in names] for b in swing["proved_box_list"]])
    hi = np.array([[b[n][1] for n in names] for b in swing["proved_box_list"]])
    rng = np.random.default_rng(20_000_000)
    pick = rng.choice(len(lo), size=300, p=np.prod(hi - lo, axis=1) / np.prod(hi - lo, axis=1).sum())
    X0 = rng.uniform(lo[pick], hi[pick])
    spec = plant_spec.parse(path, tomllib.loads(path.read_text()))
    plant = spec.plant
    closed = Closed(plant.dynamics, BoxTree(tree_mod.load(ROOT / "verify" / "trees" / "pendulum.json"),
                                            plant.action.n))
    inv = swing["joined_invariant_set"]
    per = np.array(plant.dynamics.periodic)
    into = _inside_any(Ellipsoid(np.array(inv["center"]), np.array(inv["P"]), inv["r"]),
                       swing["joined_invariant"]["copies"], per)
    cert = spec.certificates[1]
    goal, safe = SetBox(*cert.goal, per), SetBox(*cert.safe, per)
    env = plant.make_env()
    scores = [_score(gym_states(plant, closed, x, cert.horizon, env), goal, safe, cert.horizon, into) for x in X0]
    assert max(scores) <= 1.0, X0[int(np.argmax(scores))]
