"""Shared by the report tests: traces from the tree itself and a stand-in linear teacher (never in the package)."""

from __future__ import annotations

import atexit
import functools
import json
import shutil
import tempfile
from pathlib import Path

import numpy as np

from treegen import tree as tree_mod
from treegen.report import build_report
from treegen.report.traces import check_traces
from treegen.rollouts import rollout

SAMPLE_TREE = Path(__file__).parent / "data" / "sample_tree.json"


def stand_in_teacher(obs: np.ndarray) -> np.ndarray:
    """A linear law in place of the TD3 teacher, so the report tests need no torch."""
    obs = np.atleast_2d(obs)
    return np.clip(30 * obs[:, 1] + 4 * obs[:, 3] + 0.3 * obs[:, 0] + 0.8 * obs[:, 2], -3.0, 3.0)


def make_traces(tree, episodes: int = 2, steps: int = 120, seed: int = 0, n_fidelity: int = 600,
                curve: bool = True) -> dict:
    """The traces dict treegen.evaluate.collect_traces makes, with the stand-in teacher."""
    rng = np.random.default_rng(seed)
    states = rng.normal(0.0, [0.3, 0.05, 0.3, 0.3], size=(n_fidelity, 4))
    teacher = rollout(stand_in_teacher, episodes, steps, seed)
    student = rollout(tree.predict, episodes, steps, seed)
    k = 12 if curve else 0
    return {
        "fidelity_states": states, "fidelity_teacher": stand_in_teacher(states), "fidelity_tree": tree.predict(states),
        "teacher_obs": teacher.obs, "teacher_act": teacher.act, "tree_obs": student.obs, "tree_act": student.act,
        "curve_step": np.linspace(1000.0, 12000.0, k), "curve_return": np.linspace(10.0, 1000.0, k) ** 1.0,
        "dt": np.array(0.04),
    }


def sample_tree():
    return tree_mod.load(SAMPLE_TREE)


def affine_sample_tree():
    """A depth-2 tree over the sample tree's features: three leaves hold a clipped LQR-like law (u = -K x with the
    plant's dlqr gains, a different bias each; it balances), one far-tilted leaf a constant push."""
    base = sample_tree()
    law = ((1, 7.59), (3, 1.36), (0, 0.59), (2, 1.05))  # theta, theta_dot, x, x_dot
    nodes = (
        tree_mod.Node(id=0, feature=4, threshold=0.0, left=1, right=4, missing_left=True),
        tree_mod.Node(id=1, feature=1, threshold=-0.15, left=2, right=3),
        tree_mod.Node(id=2, value=-3.0, samples=10),
        tree_mod.Node(id=3, value=-0.02, samples=400, law=law),
        tree_mod.Node(id=4, feature=3, threshold=0.5, left=5, right=6, missing_left=False),
        tree_mod.Node(id=5, value=0.02, samples=400, law=law),
        tree_mod.Node(id=6, value=0.0, samples=50, law=((3, 1.36), (1, 7.59))),
    )
    return tree_mod.Tree(base.inputs, base.features, nodes, base.action_name, base.action_low, base.action_high,
                         {"note": "a hand-made affine-leaf tree for the report tests"})


@functools.lru_cache(maxsize=None)
def shared_affine_report():
    """The report of affine_sample_tree: tree, traces, folder."""
    tree = affine_sample_tree()
    traces = make_traces(tree, episodes=2, steps=120, seed=3)
    root = Path(tempfile.mkdtemp(prefix="treegen-affine-report-test-"))
    atexit.register(shutil.rmtree, root, True)
    out = root / "report"
    build_report(tree, traces, out, source="affine_sample_tree")
    return tree, traces, out


VERIFY_REPORT = {"properties": [{"name": "saturation_sign", "status": "proved", "seconds": 0.12},
                                {"name": "bounded_output", "status": "refuted", "counterexample": {"theta": 0.1}}]}


@functools.lru_cache(maxsize=None)
def shared_report():
    """One full report (figures take seconds to draw) for every report test module in this process: tree, traces,
    folder. Tests only read it."""
    tree = sample_tree()
    traces = make_traces(tree, episodes=2, steps=120, seed=3)
    root = Path(tempfile.mkdtemp(prefix="treegen-report-test-"))
    atexit.register(shutil.rmtree, root, True)
    verify = root / "verify.json"
    verify.write_text(json.dumps(dict(VERIFY_REPORT, tree_sha256=tree.sha256)))
    out = root / "report"
    index = build_report(tree, traces, out, verify_report=verify, source=str(SAMPLE_TREE))
    assert index == out / "index.html"
    return tree, traces, out


def test_stand_in_traces_have_the_shape_collect_traces_promises():
    t = sample_tree()
    traces = check_traces(make_traces(t, episodes=2, steps=30))
    assert traces["tree_obs"].shape == (2, 31, 4) and traces["teacher_act"].shape == (2, 30)
    assert np.array_equal(traces["fidelity_tree"], t.predict(traces["fidelity_states"]))
