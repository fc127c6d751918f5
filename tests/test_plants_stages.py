"""Every stage on the plants with one continuous action: the tree file's plant, --plant, a user's own plant (TOML
and module:factory), and the bad inputs that must stop before any work. Tiny budgets; the long runs are slow."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from treegen import plants
from treegen import tree as tree_mod
from treegen.cli import main

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "examples" / "plants"
MOUNTAIN_CAR_TEACHER = ROOT / "treegen" / "data" / "teachers" / "MountainCarContinuous-v0"
PENDULUM_TEACHER = ROOT / "treegen" / "data" / "teachers" / "Pendulum-v1"
SAMPLE = ROOT / "tests" / "data" / "sample_tree.json"
TINY = ["--rollout-episodes", "3", "--rollout-steps", "60", "--dagger-iters", "1", "--validation-episodes", "2",
        "--episodes", "2"]


def one_line_error(capsys, argv, *words) -> str:
    """treegen argv exits 2 with one `treegen: error:` line holding every word."""
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("treegen: error: ") and "\n" not in err, err
    for w in words:
        assert w in err, err
    return err


def gym_check():
    sys.path.insert(0, str(EXAMPLE))
    import gym_check as mod

    return mod


# --- the tree file records its plant ----------------------------------------------------------------------------
def test_tree_file_plant_round_trips_and_the_default_keeps_old_bytes(tmp_path):
    t = tree_mod.load(SAMPLE)
    assert t.plant == "InvertedPendulum-v5" and "plant" not in t.to_dict()
    assert tree_mod.loads(SAMPLE.read_bytes()).to_bytes() == SAMPLE.read_bytes()
    doc = t.to_dict()
    doc["plant"] = "Pendulum-v1"
    moved = tree_mod.from_dict(doc)
    assert moved.plant == "Pendulum-v1" and moved.to_dict()["plant"] == "Pendulum-v1"
    doc["plant"] = 3
    with pytest.raises(tree_mod.TreeFileError, match="'plant'"):
        tree_mod.from_dict(doc)


def test_generated_tree_is_unchanged_and_names_no_plant():
    generated = json.loads((ROOT / "generated" / "tree.json").read_text())
    assert "plant" not in generated and tree_mod.load(ROOT / "generated" / "tree.json").plant == plants.DEFAULT_PLANT


def test_treegen_plants_lists_the_nine(capsys):
    assert main(["plants"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [ln.split(":")[0] for ln in lines] == plants.ids()[:9]
    assert "Pendulum-v1: obs 3 [cos_theta, sin_theta, theta_dot], action Box(torque [-2, 2] N m)" in lines


def test_every_one_output_plant_names_a_shipped_verify_spec():
    from treegen.resources import spec_file

    for pid in ("InvertedPendulum-v5", "InvertedDoublePendulum-v5", "Pendulum-v1", "MountainCarContinuous-v0"):
        p = plants.get(pid)
        assert spec_file(p.spec("verify")).is_file()


# --- bad input: one line, exit 2, before any work ---------------------------------------------------------------
def test_unknown_plant_id(capsys, tmp_path):
    one_line_error(capsys, ["distill", "--plant", "Nope-v9", "--out", tmp_path / "o"], "unknown plant 'Nope-v9'")
    assert not (tmp_path / "o").exists()


def test_tree_of_another_plant_than_plant_flag(capsys, tmp_path):
    one_line_error(capsys, ["evaluate", SAMPLE, "--plant", "Pendulum-v1"], "InvertedPendulum-v5", "Pendulum-v1")
    one_line_error(capsys, ["verify", SAMPLE, "--plant", "MountainCarContinuous-v0", "--no-teacher"],
                   "InvertedPendulum-v5", "MountainCarContinuous-v0")


def test_teacher_trained_on_another_plant(capsys, tmp_path):
    one_line_error(capsys, ["distill", "--plant", "Pendulum-v1", "--teacher", MOUNTAIN_CAR_TEACHER, "--out",
                            tmp_path / "o"], "MountainCarContinuous-v0", "not Pendulum-v1")
    one_line_error(capsys, ["distill", "--plant", "MountainCarContinuous-v0", "--teacher",
                            ROOT / "treegen" / "data" / "teacher", "--out", tmp_path / "o"],
                   "InvertedPendulum-v5", "not MountainCarContinuous-v0")
    assert not (tmp_path / "o").exists()


def test_certify_names_the_plant_it_has_no_dynamics_for(capsys, tmp_path):
    from pathlib import Path

    swimmer = Path(__file__).parents[1] / "docs" / "results-plants" / "trees" / "Swimmer-v5.json"
    one_line_error(capsys, ["certify", swimmer], "no dynamics for certificates for plant Swimmer-v5",
                   "it has no rest state to hold")


def test_a_tree_that_cannot_hold_idp_is_not_certified_on_its_sampled_w_spec(capsys, tmp_path):
    from treegen import plants, tree as tree_mod

    p = plants.get("InvertedDoublePendulum-v5")
    t = tree_mod.Tree(p.obs_names, tuple(tree_mod.Feature(n, ((i, 1.0),)) for i, n in enumerate(p.obs_names)),
                      (tree_mod.Node(0, value=0.0),), "force", -1.0, 1.0, {}, p.id)
    tree_mod.save(t, tmp_path / "idp.json")
    assert main(["certify", str(tmp_path / "idp.json")]) == 1  # a zero force holds nothing upright
    assert "[sampled W, not proved]" in capsys.readouterr().out


def test_lqr_is_the_pendulums(capsys, tmp_path):
    one_line_error(capsys, ["teacher", "lqr", "--plant", "Pendulum-v1", "--out", tmp_path / "t"], "Pendulum-v1")


PLANT_TOML = (EXAMPLE / "point_mass.toml").read_text()


@pytest.mark.parametrize("edit, field", [
    (lambda s: s.replace('id = "PointMass-v0"\n', ""), "'id'"),
    (lambda s: s.replace("control_period = 0.05", "control_period = -1"), "'control_period'"),
    (lambda s: s.replace('units = ["N"]', 'units = ["N", "N"]'), "'action'"),
    (lambda s: s.replace("low = -2.0\nhigh = 2.0", "low = 2.0\nhigh = -2.0"), "'observation[0].low'"),
    (lambda s: "colour = 'red'\n" + s, "'colour'"),
    (lambda s: s.replace('kind = "box"', 'kind = "box"\nlimits = 3'), "'action.limits'"),
    (lambda s: s.replace('name = "v"', 'name = "x"'), "'observation'"),
])
def test_plant_toml_missing_or_inconsistent_field(capsys, tmp_path, edit, field):
    path = tmp_path / "bad.toml"
    path.write_text(edit(PLANT_TOML))
    one_line_error(capsys, ["plants", "--plant", path], str(path), field)


def test_env_that_cannot_be_made_names_the_package(capsys, tmp_path):
    path = tmp_path / "missing.toml"
    path.write_text('packages = ["nosuchpkg_xyz"]\n' + PLANT_TOML.replace(
        'env_id = "point_mass:PointMass-v0"', 'env_id = "nosuchpkg_xyz:Foo-v0"').replace('id = "PointMass-v0"', 'id = "Foo-v0"'))
    one_line_error(capsys, ["teacher", "train", "--plant", path, "--out", tmp_path / "t", "--no-progress"],
                   "Foo-v0", "nosuchpkg_xyz")
    assert not (tmp_path / "t").exists()


# --- end to end on tiny budgets, per plant ------------------------------------------------------------------------
def _mountain_car_tree(tmp_path) -> Path:
    out = tmp_path / "mc"
    assert main(["distill", "--plant", "MountainCarContinuous-v0", "--out", str(out), "--rollout-episodes", "4",
                 "--dagger-iters", "1", "--validation-episodes", "2", "--episodes", "3"]) == 0
    return out / "tree.json"


def test_mountain_car_from_the_shipped_oracle_through_export_verify_cosim(tmp_path, capsys):
    tree_path = _mountain_car_tree(tmp_path)
    t = tree_mod.load(tree_path)
    assert t.plant == "MountainCarContinuous-v0" and t.inputs == ("position", "velocity") and t.action_name == "force"
    export = tree_path.parent / "export"  # beside the tree, where cosim finds the FMU's source tree
    for fmt in ("py", "fmu"):
        assert main(["export", str(tree_path), "--format", fmt, "--out", str(export)]) == 0
    assert main(["verify", str(tree_path)]) == 0  # the plant's default spec, sampled against its shipped teacher
    assert main(["cosim", str(export / "treegen_controller.fmu"), "--episodes", "2", "--steps", "150",
                 "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "max_abs_position" in out and "trajectories identical" in out
    r = gym_check().check(str(export / "treegen_controller.py"), "MountainCarContinuous-v0",
                          str(MOUNTAIN_CAR_TEACHER), episodes=5, seed=700_000)
    assert r["within_10_percent"], r


@pytest.mark.parametrize("plant_id", ["Pendulum-v1", "InvertedDoublePendulum-v5"])
def test_tiny_td3_teacher_distil_export_verify_cosim(tmp_path, capsys, plant_id):
    teacher = tmp_path / "teacher"
    main(["teacher", "train", "--plant", plant_id, "--out", str(teacher), "--total-timesteps", "300",
          "--learning-starts", "200", "--no-progress"])
    meta = json.loads((teacher / "teacher.json").read_text())
    assert meta["plant"] == plant_id and meta["steps"] == 300 and meta["command"].startswith("treegen teacher train")
    assert meta["observation"] == list(plants.get(plant_id).obs_names) and meta["eval_returns"]
    out = tmp_path / "tree"
    assert main(["distill", "--teacher", str(teacher), "--out", str(out), "--features", "raw", "--max-depth", "2"]
                + TINY) == 0
    tree_path = out / "tree.json"
    assert tree_mod.load(tree_path).plant == plant_id
    assert main(["evaluate", str(tree_path), "--teacher", str(teacher), "--episodes", "2"]) == 0
    for fmt in ("py", "c", "fmu"):
        assert main(["export", str(tree_path), "--format", fmt, "--out", str(out / "export")]) == 0
    assert main(["verify", str(tree_path), "--no-teacher"]) in (0, 1)  # the tiny teacher's tree may break a sign
    capsys.readouterr()
    assert main(["cosim", str(out / "export" / "treegen_controller.fmu"), "--episodes", "1", "--steps", "50",
                 "--no-progress"]) == 0
    assert "trajectories identical" in capsys.readouterr().out


def test_users_own_environment_through_distill_and_export(tmp_path, monkeypatch, capsys):
    monkeypatch.syspath_prepend(str(EXAMPLE))
    import point_mass

    point_mass.write_teacher(tmp_path / "teacher")
    for i, spec in enumerate((str(EXAMPLE / "point_mass.toml"), "point_mass:plant")):
        monkeypatch.setattr(plants, "_EXTRA", {})  # one process, two statements of PointMass-v0: one at a time
        out = tmp_path / f"tree{i}"
        assert main(["distill", "--plant", spec, "--teacher", str(tmp_path / "teacher"), "--out", str(out),
                     "--features", "raw"] + TINY) == 0
        assert tree_mod.load(out / "tree.json").plant == "PointMass-v0"
        assert main(["export", str(out / "tree.json"), "--format", "py", "--out", str(out / "export")]) == 0
    capsys.readouterr()
    r = gym_check().check(str(tmp_path / "tree1" / "export" / "treegen_controller.py"), "point_mass:plant",
                          str(tmp_path / "teacher"), episodes=5, seed=123)
    assert np.isfinite(r["tree_mean_return"])


# --- the long runs ------------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_pendulum_recipe_gives_at_most_8_leaves_at_minus_160_in_gymnasium(tmp_path):
    """The recipe's tree (issue 21's Pendulum-v1 target: at most 8 leaves, mean >= -160 over 100 unseen episodes)."""
    out = tmp_path / "pendulum"
    assert main(["distill", "--plant", "Pendulum-v1", "--out", str(out)]) == 0
    tree = tree_mod.load(out / "tree.json")
    assert len(tree.leaves) <= 8 and tree.has_products
    assert main(["export", str(out / "tree.json"), "--format", "py", "--out", str(out / "export")]) == 0
    r = gym_check().check(str(out / "export" / "treegen_controller.py"), "Pendulum-v1", str(PENDULUM_TEACHER),
                          episodes=100, seed=700_000)
    assert r["tree_mean_return"] >= -160.0, r
