"""Closed-loop distillation of plants with several outputs or a discrete action (fit_for_actions in distill), their
per-output chatter, the plants grid of `treegen sweep`, and the bad inputs. Tiny budgets throughout."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from treegen import jsonio, plants
from treegen import tree as tree_mod
from treegen.cli import main
from treegen.errors import TreegenError
from treegen.tree import Feature, Node, Tree

ROOT = Path(__file__).resolve().parent.parent
TINY = {"rollout_episodes": 3, "rollout_steps": 100, "dagger_iters": 1, "validation_episodes": 2}


def _raw(plant):
    return tuple(Feature(n, ((i, 1.0),)) for i, n in enumerate(plant.obs_names))


def _write_tree_teacher(folder: Path, tree: Tree) -> Path:
    """A teacher folder of kind "tree": an analytic law the test states exactly."""
    folder.mkdir(parents=True, exist_ok=True)
    tree_mod.save(tree, folder / "law.json")
    p = plants.get(tree.plant)
    (folder / "teacher.json").write_text(json.dumps({"kind": "tree", "law": "law.json", "plant": p.id,
                                                     "env_id": p.env_id, "observation": list(p.obs_names),
                                                     "seed": None, "steps": 0}))
    return folder


def cartpole_oracle(folder: Path) -> Path:
    """CartPole's analytic oracle (examples/oracle_teachers): a class tree on theta + 0.5 theta_dot."""
    sys.path.insert(0, str(ROOT / "examples" / "oracle_teachers"))
    try:
        import cartpole_pole_urgency
    finally:
        sys.path.pop(0)
    return cartpole_pole_urgency.main(str(folder), episodes=1)


def swimmer_oracle(folder: Path) -> Path:
    """A Swimmer law with two outputs on one leaf: each joint torque pulls its joint back (clipped affine laws)."""
    p = plants.get("Swimmer-v5")
    i1, i2 = p.obs_index("joint1_angle"), p.obs_index("joint2_angle")
    leaf = Node(id=0, value=0.0, law=((i1, -2.0),), values=(0.0, 0.1), laws=(((i1, -2.0),), ((i2, -2.0),)))
    return _write_tree_teacher(folder, Tree(p.obs_names, _raw(p), (leaf,), actions=plants.tree_actions(p.action),
                                            plant=p.id))


@pytest.fixture(scope="module")
def cartpole_teacher(tmp_path_factory):
    from treegen.teacher import load_teacher

    return load_teacher(cartpole_oracle(tmp_path_factory.mktemp("cartpole") / "teacher"))


def test_cartpole_distils_a_class_tree_that_balances_like_its_oracle(cartpole_teacher):
    from treegen.distill import config_for, distill
    from treegen.evaluate import evaluate_policy

    cfg = config_for("CartPole-v1", **TINY)
    tree, info = distill(cfg, cartpole_teacher, "CartPole-v1")
    assert tree.is_discrete and tree.labels == ("left", "right") and tree.plant == "CartPole-v1"
    assert len(tree.leaves) <= 4 and info["fit"].startswith("DecisionTreeClassifier")
    assert info["exploration"]["kind"] == "epsilon-greedy"
    a, b = info["validation_seeds"]
    assert b - a == cfg.validation_episodes - 1 and a >= 50_000_000  # no data rollout starts there
    assert tree.predict(np.zeros((3, 4))).dtype == np.int64
    m, _ = evaluate_policy(tree.predict, cartpole_teacher, episodes=3, plant="CartPole-v1")
    assert m["mean_return"] == 500.0 and m["success_rate"] == 1.0 and m["agreement"] > 0.95
    assert m["per_output"] == {"push": {"action_changes_per_s": m["action_changes_per_s"]}}
    again, _ = distill(cfg, cartpole_teacher, "CartPole-v1")
    assert again.to_bytes() == tree.to_bytes()  # deterministic
    assert tree_mod.loads(tree.to_bytes()).plant == "CartPole-v1"  # a version-3 file keeps its plant


def test_swimmer_distils_a_vector_tree_on_one_shared_partition(tmp_path):
    """Swimmer with 100-step episodes (the same plant otherwise): a tree with a law per joint torque per leaf."""
    from treegen.distill import config_for, distill
    from treegen.evaluate import evaluate_policy
    from treegen.teacher import load_teacher

    teacher = load_teacher(swimmer_oracle(tmp_path / "teacher"))
    short = dataclasses.replace(plants.get("Swimmer-v5"), episode_steps=100)
    tree, info = distill(config_for(short, max_depth=2, **{**TINY, "validation_episodes": 1}), teacher, short)
    assert tree.plant == "Swimmer-v5" and tree.n_outputs == 2 and len(tree.leaves) <= 4
    assert all(all(nd.output(j)[1] for j in range(2)) for nd in tree.leaves if nd.samples >= 50)
    assert info["exploration"]["kind"] == "gaussian" and "shared partition" in info["fit"]
    m, _ = evaluate_policy(tree.predict, teacher, episodes=1, plant=short,
                           heldout=(lambda s: (s, teacher.act(s)))(np.random.default_rng(0).normal(0, 0.3, (200, 8))))
    assert set(m["per_output"]) == {"torque_joint1", "torque_joint2"}  # chatter by output name
    assert m["per_output"]["torque_joint1"]["sign_switches_per_s_deadband"] >= 0
    assert set(m["fidelity_per_output"]["torque_joint2"]) == {"mse", "r2"}
    assert m["r2_visited"] > 0.9  # a linear law per output per leaf follows the teacher's clipped laws


@pytest.mark.slow
def test_swimmer_distils_a_vector_tree_through_the_cli(tmp_path, capsys):
    teacher = swimmer_oracle(tmp_path / "teacher")
    out = tmp_path / "tree"
    assert main(["distill", "--plant", "Swimmer-v5", "--teacher", str(teacher), "--out", str(out), "--max-depth", "2",
                 "--rollout-episodes", "2", "--rollout-steps", "100", "--dagger-iters", "1",
                 "--validation-episodes", "1", "--episodes", "1"]) == 0
    t = tree_mod.load(out / "tree.json")
    assert t.plant == "Swimmer-v5" and t.n_outputs == 2 and t.version == 3
    metrics = json.loads((out / "metrics.json").read_text())["tree"]
    assert set(metrics["per_output"]) == {"torque_joint1", "torque_joint2"}
    assert metrics["r2_visited"] > 0.9  # a linear law per output per leaf follows the teacher's clipped laws
    prov = t.provenance["data"]
    assert prov["exploration"]["kind"] == "gaussian" and "shared partition" in prov["fit"]
    capsys.readouterr()
    assert main(["evaluate", str(out / "tree.json"), "--teacher", str(teacher), "--episodes", "1"]) == 0
    assert "chatter per output" in capsys.readouterr().out


def test_chatter_is_counted_per_output_by_name():
    from treegen.metrics import chatter_by_output, closed_loop

    swimmer = plants.get("Swimmer-v5")
    act = np.zeros((1, 10, 2))
    act[0, :, 0] = [1, -1] * 5  # 9 switches beyond the deadband on output 0
    act[0, :, 1] = [0.01, -0.01] * 5  # inside the deadband (0.05): switches raw, none counted
    obs = np.zeros((1, 11, swimmer.obs_dim))
    m = closed_loop(obs, act, returns=np.zeros(1), plant=swimmer)
    dt = swimmer.control_period
    per = m["per_output"]
    assert per["torque_joint1"]["sign_switches_per_s_deadband"] == pytest.approx(9 / (10 * dt))
    assert per["torque_joint2"]["sign_switches_per_s_deadband"] == 0.0
    assert per["torque_joint2"]["sign_switches_per_s"] == pytest.approx(9 / (10 * dt))
    assert chatter_by_output(m, swimmer) == {"torque_joint1": pytest.approx(9 / (10 * dt)), "torque_joint2": 0.0}
    cart = plants.get("CartPole-v1")
    m = closed_loop(np.zeros((1, 5, 4)), np.array([[0.0, 1.0, 1.0, 0.0]]), returns=np.zeros(1), plant=cart)
    assert chatter_by_output(m, cart) == {"push": pytest.approx(2 / (4 * cart.control_period))}


def test_plants_grid_row_for_a_plant_without_teacher_and_with_one(tmp_path, monkeypatch):
    import treegen.resources
    from treegen import sweep

    # every registered plant ships a teacher: an empty shipped folder stands for a plant without one
    monkeypatch.setattr(treegen.resources, "SHIPPED_TEACHERS", tmp_path / "no-teachers")
    md = sweep.run_plants_grid(tmp_path / "g", ["Acrobot-v1"], episodes=2, robustness_episodes=1, jobs=1)
    doc = json.loads((tmp_path / "g" / "plants.json").read_text())
    jsonschema.Draft202012Validator(jsonio.schema(doc["format"])).validate(doc)
    (row,) = doc["rows"]
    assert row["status"] == "no shipped teacher" and "treegen teacher train --plant Acrobot-v1" in row["note"]
    assert "| Acrobot-v1 | no shipped teacher |" in md
    # a plant with a teacher: tree and teacher on the grid's seeds, robustness margins, anchors, time to distil
    teacher = cartpole_oracle(tmp_path / "teacher")
    real = treegen.resources.shipped_teacher
    monkeypatch.setattr(treegen.resources, "shipped_teacher", lambda pid=None: teacher if pid == "CartPole-v1"
                        else real(pid))
    row = sweep.plant_row("CartPole-v1", episodes=3, robustness_episodes=2, base=TINY)
    jsonschema.Draft202012Validator(jsonio.schema("treegen.plants-sweep")).validate({**doc, "rows": [row]})
    assert row["tree"]["mean_return"] == row["teacher"]["mean_return"] == 500.0
    assert row["tree"]["share_at_threshold"] == 1.0 and set(row["tree"]["chatter"]) == {"push"}
    assert set(row["robustness"]) == {"push", "sensor_noise"}, row["robustness"]
    assert row["robustness"]["push"]["tree"] is not None
    assert {a["method"] for a in row["anchors"]} >= {"ITER", "VIPER"} and row["distill"]["wall_s"] >= 0


@pytest.mark.parametrize("argv, needle", [
    (["distill", "--plant", "Acrobot-v1", "--out", "{out}"], "treegen ships no teacher for it"),
    (["distill", "--plant", "CartPole-v1", "--out", "{out}", "--sigma", "1.5"], "probability of a random action"),
    (["distill", "--plant", "CartPole-v1", "--out", "{out}", "--viper"], "--viper"),
    (["sweep", "--grid", "plants", "--out", "{out}", "--teacher", "{out}"], "drop --teacher"),
    (["sweep", "--grid", "plants", "--out", "{out}", "--cluster", "tcp://127.0.0.1:1", "--scheduler",
      "tcp://127.0.0.1:1"], "give one"),
    (["sweep", "--grid", "plants", "--out", "{out}", "--set", "sigma=2"], "--sigma=2.0"),
])
def test_bad_input_is_one_line_before_any_work(tmp_path, capsys, monkeypatch, argv, needle):
    import treegen.resources

    out = tmp_path / "out"
    if "ships no teacher" in needle:  # every registered plant ships one: an empty shipped folder stands for none
        monkeypatch.setattr(treegen.resources, "SHIPPED_TEACHERS", tmp_path / "no-teachers")
    assert main([a.format(out=out) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("treegen: error: ") and "\n" not in err and needle in err, err
    assert not out.exists()


def test_vector_settings_the_fit_cannot_honour_are_refused():
    from treegen.distill import config_for, validate_config

    with pytest.raises(TreegenError, match="teacher's linear law is one feature"):
        validate_config(config_for("Hopper-v5", features="teacher_projection"), "Hopper-v5")
    for pid in ("CartPole-v1", "MountainCarContinuous-v0", "Acrobot-v1", "LunarLanderContinuous-v3", "Swimmer-v5",
                "Hopper-v5", "InvertedDoublePendulum-v5"):
        validate_config(config_for(pid), pid)  # every recipe is a valid config of its plant


def test_results_md_holds_the_committed_plants_table():
    """docs/RESULTS.md's "Results across plants" table is the writer's output on the committed plants.json."""
    from treegen.sweep import format_plants_markdown

    folder = ROOT / "docs" / "results-plants"
    doc = json.loads((folder / "plants.json").read_text())
    jsonschema.Draft202012Validator(jsonio.schema(doc["format"])).validate(doc)
    md = format_plants_markdown(doc)
    assert (folder / "plants.md").read_text() == md
    builtin = {pid for pid in plants.ids() if plants.get(pid).source == "builtin"}
    assert {r["plant"] for r in doc["rows"]} == builtin  # one row per registered plant
    assert md in (ROOT / "docs" / "RESULTS.md").read_text()


def test_results_md_targets_table_quotes_the_committed_plants_rows():
    """docs/RESULTS.md's issue-21 targets table: each row's leaves, tree mean, teacher mean and tree/teacher
    percentage are its plants.json row's."""
    import re

    text = (ROOT / "docs" / "RESULTS.md").read_text()
    table = text[text.index("| plant | target | this table | met? |"):text.index("- **Recipes were chosen on other seeds.**")]
    rows = {r["plant"]: r for r in json.loads((ROOT / "docs" / "results-plants" / "plants.json").read_text())["rows"]}

    def same(quoted, value):
        return quoted == f"{value:.{len(quoted.split('.')[1]) if '.' in quoted else 0}f}"

    lines = [line for line in table.splitlines()[2:] if line.strip()]
    assert len(lines) == len(rows)
    for line in lines:
        plant_id, _, cell, _ = [c.strip() for c in line.strip("|").split("|")]
        r = rows[plant_id.split(",")[0]]
        if plant_id.startswith("InvertedPendulum-v5"):  # the TD3 row of this table, then the ARS path's own page
            chatter, margin, teacher_margin = re.search(
                r"TD3 \(this table\): \d+ leaves, .*?, but ([\d.]+) switches/s and a push margin of ([\d.]+) rad/s "
                r"\(the teacher's ([\d.]+)\)", cell).groups()
            assert same(chatter, r["tree"]["chatter"]["force"])
            assert (float(margin), float(teacher_margin)) == (r["robustness"]["push"]["tree"],
                                                               r["robustness"]["push"]["teacher"])
            continue
        leaves, tree_mean = re.match(r"(\d+) leaves, (-?[\d.]+)", cell).groups()
        assert int(leaves) == r["tree"]["leaves"] and same(tree_mean, r["tree"]["mean_return"]), plant_id
        teacher = re.search(r"(?:teacher|against) (-?[\d.]+)", cell)
        if teacher:
            assert same(teacher.group(1), r["teacher"]["mean_return"]), plant_id
        share = re.search(r"\(([\d.]+)%\)", cell)
        if share and teacher:
            assert same(share.group(1), 100 * r["tree"]["mean_return"] / r["teacher"]["mean_return"]), plant_id
