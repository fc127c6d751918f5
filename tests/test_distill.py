"""Distillation: determinism, the options, the tree it writes."""

import numpy as np
import pytest

from treegen.distill import DistillConfig, distill, distill_to_dir, validate_config
from treegen.errors import TreegenError
from treegen.teacher import Teacher

SMALL = dict(rollout_episodes=4, rollout_steps=150, validation_episodes=3)
NOMINAL = dict(perturb_push=0.0, perturb_reset=0.0, perturb_sensor_noise=0.0, perturb_model=0.0)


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


# --- affine leaves ---------------------------------------------------------------------------------
def test_affine_leaves_fit_a_law_per_leaf_and_write_version_2(tmp_path, teacher):
    import json

    cfg = DistillConfig(seed=0, max_depth=2, leaves="affine", dagger_iters=0, **SMALL)
    distill_to_dir(cfg, None, tmp_path / "a", episodes=2)
    distill_to_dir(cfg, None, tmp_path / "b", episodes=2)
    raw = (tmp_path / "a" / "tree.json").read_bytes()
    assert raw == (tmp_path / "b" / "tree.json").read_bytes()
    doc = json.loads(raw)
    assert doc["version"] == 2
    leaves = doc["provenance"]["data"]["leaves"]
    assert leaves["kind"] == "affine" and leaves["law_features"] == ["x", "theta", "x_dot", "theta_dot"]
    assert leaves["affine_leaves"] >= 1 and leaves["affine_leaves"] + leaves["constant_leaves"] <= 4


def test_affine_law_recovers_an_exactly_linear_teacher():
    from treegen import features
    from treegen.distill import _fit

    rng = np.random.default_rng(0)
    states = rng.normal(0, 0.05, size=(400, 4))
    w = np.array([0.5, 8.0, 1.0, 1.5])
    labels = states @ w + 0.1
    cfg = DistillConfig(max_depth=1, leaves="affine", affine_ridge=0.0, affine_min_samples=10)
    tree = _fit(cfg, features.build("raw"), states, labels, np.ones(len(states)))
    for nd in tree.leaves:
        assert nd.is_affine
        assert np.allclose([c for _, c in nd.law], w, atol=1e-9) and abs(nd.value - 0.1) < 1e-9
    assert np.allclose(tree.predict(states), np.clip(labels, -3, 3), atol=1e-9)


def test_small_leaves_fall_back_to_constants(teacher):
    cfg = DistillConfig(seed=0, max_depth=2, leaves="affine", affine_min_samples=10**9, dagger_iters=0, **SMALL)
    t, info = distill(cfg, teacher)
    assert not any(nd.is_affine for nd in t.leaves)
    assert info["leaves"]["affine_leaves"] == 0


# --- perturbation-aware DAgger -----------------------------------------------------------------------
def test_sample_perturbations_ranges_and_off():
    from treegen.rollouts import sample_perturbations

    assert sample_perturbations(3, 10, np.random.default_rng(0)) is None
    p = sample_perturbations(50, 40, np.random.default_rng(0), push=0.5, pushes=2, reset_width=0.1,
                             sensor_noise=0.02, model_spread=0.5)
    assert p.kicks.shape == (50, 40) and np.all(np.count_nonzero(p.kicks, axis=1) <= 2)
    assert np.abs(p.kicks).max() <= 0.5 and 0.01 <= p.init_noise.min() and p.init_noise.max() <= 0.1
    assert 0 <= p.sensor_noise.min() and p.sensor_noise.max() <= 0.02
    for m in (p.pole_mass, p.gear, p.cart_damping):
        assert 1 / 1.5 <= m.min() and m.max() <= 1.5


def test_perturbed_dagger_validates_under_perturbations_and_is_deterministic(teacher):
    cfg = DistillConfig(seed=1, dagger_iters=1, perturb_push=0.5, perturb_reset=0.05, perturb_sensor_noise=0.01,
                        perturb_model=0.2, **SMALL)
    t1, info = distill(cfg, teacher)
    t2, _ = distill(cfg, teacher)
    assert t1.to_bytes() == t2.to_bytes()
    assert all("validation_perturbed_success" in row for row in info["iterations"])
    nominal, info = distill(DistillConfig(seed=1, dagger_iters=1, **NOMINAL, **SMALL), teacher)
    assert nominal.to_bytes() != t1.to_bytes()
    assert all("validation_perturbed_success" not in row for row in info["iterations"])


@pytest.mark.parametrize("field, value", [("leaves", "cubic"), ("perturb_reset", 0.3), ("perturb_push", -1.0),
                                          ("affine_min_samples", 1), ("perturb_sensor_noise", float("nan"))])
def test_bad_perturbation_and_leaf_settings_are_refused(field, value):
    with pytest.raises(TreegenError, match=f"--{field.replace('_', '-')}="):
        validate_config(DistillConfig(**{field: value}))


def test_cli_distill_leaves_affine(tmp_path, capsys):
    from treegen.cli import main

    out = tmp_path / "d"
    assert main(["distill", "--out", str(out), "--leaves", "affine", "--max-depth", "2", "--dagger-iters", "0",
                 "--rollout-episodes", "3", "--rollout-steps", "100", "--episodes", "2"]) == 0
    assert (out / "tree.json").is_file() and (out / "metrics.json").is_file()
    assert main(["distill", "--out", str(out), "--leaves", "cubic"]) == 2  # argparse's one-line usage error
    assert "treegen: error: argument --leaves: invalid choice: 'cubic'" in capsys.readouterr().err
