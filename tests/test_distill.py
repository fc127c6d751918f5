"""Distillation: determinism, the options, the tree it writes."""

import numpy as np
import pytest

from treegen.distill import DistillConfig, distill, distill_to_dir, validate_config
from treegen.errors import TreegenError
from treegen.teacher import Teacher

SMALL = dict(rollout_episodes=4, rollout_steps=150, validation_episodes=3)


@pytest.fixture(scope="module")
def teacher():
    return Teacher()


def test_same_seed_gives_byte_identical_tree(tmp_path, teacher):
    cfg = DistillConfig(seed=3, dagger_iters=1, **SMALL)
    a = distill_to_dir(cfg, None, tmp_path / "a", episodes=2)
    b = distill_to_dir(cfg, None, tmp_path / "b", episodes=2)
    assert (tmp_path / "a" / "tree.json").read_bytes() == (tmp_path / "b" / "tree.json").read_bytes()
    assert (tmp_path / "a" / "metrics.json").read_bytes() == (tmp_path / "b" / "metrics.json").read_bytes()
    assert a == b
    other = distill_to_dir(DistillConfig(seed=4, dagger_iters=1, **SMALL), None, tmp_path / "c", episodes=2)
    assert (tmp_path / "c" / "tree.json").read_bytes() != (tmp_path / "a" / "tree.json").read_bytes()
    assert set(other["tree"]) >= {"success_rate", "mean_return", "max_abs_theta", "max_abs_x", "sign_switches_per_s",
                                  "sign_switches_per_s_deadband", "mse", "r2", "depth", "leaves", "episodes"}


@pytest.mark.parametrize("overrides", [
    {"features": "raw", "dagger_iters": 0},
    {"features": "teacher_projection", "max_depth": 2, "dagger_iters": 0},
    {"viper": True, "dagger_iters": 1},
])
def test_options(teacher, overrides):
    cfg = DistillConfig(seed=0, **{**SMALL, **overrides})
    t, info = distill(cfg, teacher)
    assert t.depth <= cfg.max_depth
    names = [f.name for f in t.features]
    assert names[:4] == ["x", "theta", "x_dot", "theta_dot"]
    if cfg.features == "teacher_projection":
        assert names[4] == "teacher_projection"
    if cfg.dagger_iters:
        assert len(info["iterations"]) >= 1


def test_pole_urgency_feature_is_data(teacher):
    t, _ = distill(DistillConfig(seed=0, dagger_iters=0, kd=0.17, **SMALL), teacher)
    pu = next(f for f in t.features if f.name == "pole_urgency")
    assert pu.terms == ((1, 1.0), (3, 0.17)) and pu.bias == 0.0


def test_bad_settings_are_refused():
    with pytest.raises(TreegenError, match="--max-depth=0"):
        validate_config(DistillConfig(max_depth=0))
    with pytest.raises(TreegenError, match="--sigma=nan"):
        validate_config(DistillConfig(sigma=float("nan")))


def test_default_recipe_balances(teacher):
    """The shipped default controller (generated/tree.json) balances: a short closed-loop check."""
    from treegen import tree
    from treegen.evaluate import closed_loop_metrics
    from treegen.rollouts import rollout

    t = tree.load("generated/tree.json")
    m = closed_loop_metrics(rollout(t.predict, 5, 1000, seed=1000), 1000)
    assert m["success_rate"] == 1.0 and t.depth <= 7
    assert np.isfinite(m["max_abs_theta"]) and m["max_abs_theta"] < 0.2
