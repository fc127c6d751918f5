"""Co-simulation: the FMU in the loop with MuJoCo reproduces the tree exactly; harder scenarios; broken FMUs."""

import json
import subprocess
import sys
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from conftest import run_without_heavy_imports
from treegen import cosim, plant, rollouts
from treegen import tree as tree_mod
from treegen.cli import main
from treegen.errors import TreegenError

SAMPLE = Path(__file__).parent / "data" / "sample_tree.json"
SHORT = cosim.Scenario(episodes=3, steps=150)


# sample_tree and sample_fmu (built once per session) come from conftest.py


def _rewrite_fmu(src: Path, dst: Path, drop=lambda name: False, edit=lambda name, data: data) -> Path:
    """A copy of an FMU with some members dropped or edited."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            if not drop(info.filename):
                zout.writestr(info.filename, edit(info.filename, zin.read(info.filename)))
    return dst


# --- the Python loop --------------------------------------------------------------------------------
@pytest.mark.parametrize("init_noise", [plant.RESET_NOISE, 0.05])
def test_loop_reproduces_the_batch_rollout(sample_tree, init_noise):
    """The single-pendulum loop is the same plant as rollouts.rollout (what `treegen evaluate` runs)."""
    sc = cosim.Scenario(episodes=3, steps=200, init_noise=init_noise)
    loop = cosim.Loop(sc)
    eps = [loop.run(cosim.tree_policy(sample_tree), i) for i in range(sc.episodes)]
    ref = rollouts.rollout(sample_tree.predict, sc.episodes, sc.steps, sc.seed, init_noise)
    for i, ep in enumerate(eps):
        assert np.array_equal(ep.obs, ref.obs[i], equal_nan=True)
        assert np.array_equal(ep.act, ref.act[i], equal_nan=True)
        assert (ep.length, ep.reward) == (ref.lengths[i], ref.rewards[i])
    assert cosim.summary_metrics(eps, sc.steps)["mean_return"] == float(np.mean(ref.rewards))


def test_push_acts_from_its_step_and_is_repeatable(sample_tree):
    calm = cosim.Scenario(episodes=1, steps=60)
    pushed = replace(calm, push_time=0.4, push_force=40.0, push_on="cart")
    assert list(pushed.push_steps) == [10]
    a = cosim.Loop(calm).run(cosim.tree_policy(sample_tree), 0)
    b = cosim.Loop(pushed).run(cosim.tree_policy(sample_tree), 0)
    b2 = cosim.Loop(pushed).run(cosim.tree_policy(sample_tree), 0)
    assert np.array_equal(a.obs[:11], b.obs[:11])  # identical up to the push
    assert b.obs[11, 2] > a.obs[11, 2] + 0.1  # the cart is shoved toward +x
    assert cosim.identical(b, b2)
    pole = cosim.Loop(replace(pushed, push_on="pole", push_force=-5.0)).run(cosim.tree_policy(sample_tree), 0)
    assert pole.obs[11, 3] < a.obs[11, 3]


def test_sensor_noise_is_seeded_and_shared_by_policies(sample_tree):
    sc = cosim.Scenario(episodes=2, steps=40, sensor_noise=(0.01, 0.002, 0.02, 0.02))
    loop = cosim.Loop(sc)
    e1 = loop.run(cosim.tree_policy(sample_tree), 0)
    e2 = loop.run(lambda obs: 0.0, 0)
    noise = sc.noise(sc.seed)
    for e in (e1, e2):  # both policies see the same noise on top of their own states
        assert np.array_equal(e.seen[: e.length], e.obs[: e.length] + noise[: e.length])
    assert noise.std(axis=0) == pytest.approx([0.01, 0.002, 0.02, 0.02], rel=0.5)
    assert not np.array_equal(sc.noise(sc.seed), sc.noise(sc.seed + 1))
    assert cosim.identical(e1, cosim.Loop(sc).run(cosim.tree_policy(sample_tree), 0))


@pytest.mark.parametrize("kwargs, message", [
    ({"episodes": 0}, "--episodes"),
    ({"steps": 0}, "--steps"),
    ({"init_noise": -1.0}, "--init-noise"),
    ({"push_time": 50.0, "steps": 100}, "outside the episode"),
    ({"push_time": 1.0, "push_on": "wheel"}, "--push-on"),
    ({"sensor_noise": (0.1, 0.2)}, "1 or 4 values"),
    ({"sensor_noise": (-0.1,)}, ">= 0"),
])
def test_bad_scenarios_are_named(kwargs, message):
    with pytest.raises(TreegenError, match=message):
        cosim.Scenario(**kwargs)


def test_sign_switch_metrics_per_episode():
    ep = cosim.Episode(0, np.zeros((6, 4)), np.zeros((5, 4)), np.array([1.0, -1.0, 0.1, -0.1, 2.0]), 5.0, 5)
    m = cosim.episode_metrics(ep, 5)
    assert m["success"] and m["return"] == 5.0
    assert m["sign_switches_per_s"] == pytest.approx(4 / (5 * plant.CONTROL_PERIOD))
    assert m["sign_switches_per_s_deadband"] == pytest.approx(2 / (5 * plant.CONTROL_PERIOD))  # 1, -1, 2


def test_cosim_module_imports_neither_torch_nor_sklearn():
    run_without_heavy_imports("import treegen.cosim")


# --- the FMU in the loop ------------------------------------------------------------------------------
def test_fmu_controller_answers_like_the_tree(sample_fmu, sample_tree):
    rng = np.random.default_rng(0)
    states = rng.normal(0, [0.5, 0.1, 0.5, 0.5], size=(300, 4))
    with cosim.FmuController(sample_fmu, sample_tree.inputs, sample_tree.action_name) as fmu:
        fmu.reset()
        got = np.array([fmu.act(s) for s in states])
        fmu.reset()  # a second episode after fmi2Reset
        again = np.array([fmu.act(s) for s in states[:10]])
    assert np.array_equal(got, sample_tree.predict(states))
    assert np.array_equal(again, got[:10])


def test_short_cosimulation_matches_the_tree_exactly(sample_fmu):
    runs = {}
    result = cosim.cosimulate(sample_fmu, SAMPLE, SHORT, policies=runs)
    match = result["match"]
    assert match == {"ok": True, "max_action_diff": 0.0, "identical_trajectories": True,
                     "fmu_steps_checked": sum(e.length for e in runs["fmu"]), "first_difference": None}
    assert result["summary"]["fmu"] == result["summary"]["tree"]
    assert len(result["episodes"]) == SHORT.episodes
    for row, f, t in zip(result["episodes"], runs["fmu"], runs["tree"]):
        assert row["fmu"] == row["tree"] and row["max_action_diff"] == 0.0 and row["identical_trajectories"]
        assert cosim.identical(f, t)
    assert result["tree_sha256"] == tree_mod.load(SAMPLE).sha256


def test_harder_scenario_still_matches(sample_fmu):
    sc = cosim.Scenario(episodes=2, steps=120, init_noise=0.05, push_time=0.2, push_force=-20.0,
                        sensor_noise=(0.005,))
    result = cosim.cosimulate(sample_fmu, SAMPLE, sc)
    assert result["match"]["ok"]
    assert result["scenario"]["push_impulse"] == pytest.approx(-20.0 * plant.CONTROL_PERIOD)


def test_a_different_tree_is_caught_at_the_first_differing_step(sample_fmu, sample_tree, tmp_path):
    """The FMU of the sample tree against a tree with one leaf changed: the first state reaching it is printed."""
    start = cosim.Loop(SHORT).batch.reset([SHORT.seed])
    leaf = int(sample_tree.apply(start)[0])
    doc = sample_tree.to_dict()
    doc["nodes"][leaf]["value"] = -doc["nodes"][leaf]["value"] if doc["nodes"][leaf]["value"] else 1.0
    other = tmp_path / "other.json"
    tree_mod.save(tree_mod.from_dict(doc), other)
    result = cosim.cosimulate(sample_fmu, other, SHORT)
    d = result["match"]["first_difference"]
    assert not result["match"]["ok"] and result["match"]["max_action_diff"] > 0
    assert (d["episode"], d["step"], d["kind"]) == (0, 0, "action")
    assert d["fmu"] == sample_tree.nodes[leaf].value and d["tree"] == doc["nodes"][leaf]["value"]
    assert "MISMATCH" in cosim.format_table(result)
    assert result["notes"] == [f"the FMU says it was exported from the tree with sha256 {sample_tree.sha256}, "
                               f"but {other} has sha256 {tree_mod.load(other).sha256}"]


def test_cli_prints_a_table_writes_a_deterministic_report(sample_fmu, tmp_path, capsys):
    args = ["cosim", str(sample_fmu), "--tree", str(SAMPLE), "--episodes", "2", "--steps", "100", "--no-progress"]
    assert main(args + ["--report", str(tmp_path / "a.json")]) == 0
    out = capsys.readouterr().out
    assert main(args + ["--report", str(tmp_path / "b.json")]) == 0
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()
    report = json.loads((tmp_path / "a.json").read_text())
    assert [r["episode"] for r in report["episodes"]] == [0, 1]
    lines = out.strip().splitlines()
    assert lines[0].startswith(f"FMU {sample_fmu} against tree {SAMPLE}") and "2 episodes" in lines[0]
    assert lines[1].split()[0] == "policy" and [ln.split()[0] for ln in lines[2:4]] == ["fmu", "tree"]
    assert "max |force_fmu - force_tree| = 0" in out and "identical" in out
    assert len(lines) == 5  # what ran, header, two policies, the verdict: no line per episode


def test_cli_exits_1_on_a_mismatch(sample_fmu, sample_tree, tmp_path, capsys):
    doc = sample_tree.to_dict()
    for nd in doc["nodes"]:
        if "value" in nd:
            nd["value"] = 0.0
    flat = tmp_path / "flat.json"
    tree_mod.save(tree_mod.from_dict(doc), flat)
    rc = main(["cosim", str(sample_fmu), "--tree", str(flat), "--episodes", "1", "--steps", "20", "--no-progress"])
    assert rc == 1
    assert "MISMATCH: first difference in episode 0 (seed 1000) at step" in capsys.readouterr().out


def test_cli_finds_the_source_tree_by_its_sha256(sample_fmu, tmp_path, capsys):
    """Without --tree: the tree the FMU names, beside it (here a folder up, as generated/tree.json is)."""
    (tmp_path / "fmu").mkdir()
    fmu = tmp_path / "fmu" / sample_fmu.name
    fmu.write_bytes(sample_fmu.read_bytes())
    args = ["cosim", str(fmu), "--episodes", "1", "--steps", "20", "--no-progress"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "was exported from the tree with sha256" in err and "give it with --tree" in err
    (tmp_path / "tree.json").write_text('{"not": "this tree"}')  # a file that is not it is skipped
    assert main(args) == 2
    capsys.readouterr()
    (tmp_path / "tree.json").write_bytes(SAMPLE.read_bytes())
    assert main(args) == 0
    assert f"against tree {tmp_path / 'tree.json'}" in capsys.readouterr().out


# --- broken FMUs: one clear line each, never a traceback -----------------------------------------------
def _cli_error(fmu, capsys) -> str:
    rc = main(["cosim", str(fmu), "--tree", str(SAMPLE), "--episodes", "1", "--steps", "5", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err
    assert err.startswith("treegen: error: FMU ") and err.count("\n") == 1
    return err


def test_not_a_zip(tmp_path, capsys):
    bad = tmp_path / "bad.fmu"
    bad.write_bytes(b"this is not an FMU\n")
    assert "not a zip archive" in _cli_error(bad, capsys)


def test_missing_file_and_directory(tmp_path, capsys):
    assert "no such file" in _cli_error(tmp_path / "nothing.fmu", capsys)
    assert "is a directory" in _cli_error(tmp_path, capsys)


def test_missing_binary(sample_fmu, tmp_path, capsys):
    fmu = _rewrite_fmu(sample_fmu, tmp_path / "nobin.fmu", drop=lambda n: n.startswith("binaries/"))
    err = _cli_error(fmu, capsys)
    assert "no binary for this platform" in err and "treegen_controller.so is missing" in err


def test_wrong_guid(sample_fmu, tmp_path, capsys):
    import re

    def edit(name, data):
        if name != "modelDescription.xml":
            return data
        return re.sub(rb'guid="[^"]*"', b'guid="{00000000-0000-0000-0000-000000000000}"', data)

    fmu = _rewrite_fmu(sample_fmu, tmp_path / "guid.fmu", edit=edit)
    err = _cli_error(fmu, capsys)
    assert "fmi2Instantiate refused it" in err and "guid" in err


def test_missing_model_description(sample_fmu, tmp_path, capsys):
    fmu = _rewrite_fmu(sample_fmu, tmp_path / "nomd.fmu", drop=lambda n: n == "modelDescription.xml")
    assert "no modelDescription.xml" in _cli_error(fmu, capsys)


def test_garbled_model_description(sample_fmu, tmp_path, capsys):
    edit = lambda name, data: data[: len(data) // 2] if name == "modelDescription.xml" else data  # noqa: E731
    fmu = _rewrite_fmu(sample_fmu, tmp_path / "garbled.fmu", edit=edit)
    assert "modelDescription.xml cannot be read" in _cli_error(fmu, capsys)


def test_truncated_archive(sample_fmu, tmp_path, capsys):
    cut = tmp_path / "cut.fmu"
    cut.write_bytes(sample_fmu.read_bytes()[:-200])
    err = _cli_error(cut, capsys)
    assert "zip" in err


def test_fmu_for_other_inputs(sample_fmu, tmp_path, capsys):
    edit = lambda name, data: data.replace(b'name="theta_dot"', b'name="omega"') if name == "modelDescription.xml" \
        else data  # noqa: E731
    fmu = _rewrite_fmu(sample_fmu, tmp_path / "inputs.fmu", edit=edit)
    assert "are not the tree's inputs" in _cli_error(fmu, capsys)


def test_an_fmi_error_status_is_reported_with_the_fmus_own_words(sample_fmu, sample_tree):
    with cosim.FmuController(sample_fmu, sample_tree.inputs, sample_tree.action_name, step_size=-0.04) as fmu:
        fmu.reset()
        said = r"at t = -?0 s fmi2DoStep returned Error; the FMU logged: .*step size"
        with pytest.raises(cosim.FmuError, match=said):
            fmu.act(np.zeros(4))
    with pytest.raises(cosim.FmuError, match="act\\(\\) after close\\(\\)"):
        fmu.act(np.zeros(4))  # the library is gone: an error, not a crash


# --- FMI 3.0 and the two call paths ---------------------------------------------------------------------
def test_fmi3_cosimulation_matches_the_tree_exactly(sample_fmu3):
    runs = {}
    sc = cosim.Scenario(episodes=3, steps=150, init_noise=0.05, push_time=0.2, push_force=-20.0,
                        sensor_noise=(0.005,))
    result = cosim.cosimulate(sample_fmu3, SAMPLE, sc, policies=runs)
    assert result["fmu"]["fmi_version"] == "3.0"
    assert result["match"]["ok"] and result["match"]["max_action_diff"] == 0.0
    assert result["match"]["fmu_steps_checked"] == sum(e.length for e in runs["fmu"]) > 0
    assert result["summary"]["fmu"] == result["summary"]["tree"]


@pytest.mark.parametrize("which", ["fmu", "fmu3"])
def test_public_api_path_equals_the_fast_path(which, sample_fmu, sample_fmu3, sample_tree):
    path = sample_fmu if which == "fmu" else sample_fmu3
    states = np.random.default_rng(3).normal(0, [0.5, 0.1, 0.5, 0.5], size=(200, 4))
    got = {}
    for fast in (True, False):
        with cosim.FmuController(path, sample_tree.inputs, sample_tree.action_name, fast=fast) as fmu:
            fmu.reset()
            got[fast] = np.array([fmu.act(s) for s in states])
    assert np.array_equal(got[True], got[False])
    assert np.array_equal(got[True], sample_tree.predict(states))


def test_public_api_path_reports_an_fmi_error(sample_fmu3, sample_tree):
    with cosim.FmuController(sample_fmu3, sample_tree.inputs, sample_tree.action_name, step_size=-0.04,
                             fast=False) as fmu:
        fmu.reset()
        with pytest.raises(cosim.FmuError, match="step size"):
            fmu.act(np.zeros(4))


def test_fmi3_error_status_is_reported_with_the_fmus_own_words(sample_fmu3, sample_tree):
    with cosim.FmuController(sample_fmu3, sample_tree.inputs, sample_tree.action_name, step_size=-0.04) as fmu:
        fmu.reset()
        with pytest.raises(cosim.FmuError, match=r"fmi3DoStep returned Error; the FMU logged: .*step size"):
            fmu.act(np.zeros(4))


def test_fmi3_cli_wrong_token_is_one_line(sample_fmu3, tmp_path, capsys):
    import re

    def edit(name, data):
        if name != "modelDescription.xml":
            return data
        return re.sub(rb'instantiationToken="[^"]*"', b'instantiationToken="{00000000-0000-0000-0000-000000000000}"', data)

    fmu = _rewrite_fmu(sample_fmu3, tmp_path / "token.fmu", edit=edit)
    err = _cli_error(fmu, capsys)
    assert "fmi3InstantiateCoSimulation refused it" in err


def test_a_tree_off_the_plant_is_refused_in_one_line(tmp_path, capsys):
    doc = tree_mod.load(SAMPLE).to_dict()
    doc["inputs"] = ["a", "theta", "x_dot", "theta_dot"]
    doc["features"][0]["terms"][0]["input"] = "a"
    other = tmp_path / "other.json"
    tree_mod.save(tree_mod.from_dict(doc), other)
    rc = main(["cosim", str(tmp_path / "x.fmu"), "--tree", str(other), "--episodes", "1", "--no-progress"])
    assert rc == 2 and "does not observe" in capsys.readouterr().err


def test_cosim_teacher_runs_with_one_torch_thread(sample_fmu, capsys):
    """`cosim --teacher` limits torch to one thread (a subprocess, so this test's torch state is untouched)."""
    code = ("import torch, sys; from treegen.cli import main; "
            f"rc = main(['cosim', {str(sample_fmu)!r}, '--tree', {str(SAMPLE)!r}, '--episodes', '1', '--steps', '20', "
            "'--teacher', '--no-progress']); assert torch.get_num_threads() == 1, torch.get_num_threads(); sys.exit(rc)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "teacher" in proc.stdout


@pytest.mark.slow
def test_fmi3_fmu_of_the_default_tree_matches_over_50_episodes(tmp_path, capsys):
    """Issue 14: the FMI 3.0 FMU of the default controller against its tree, 50 episodes of 1000 steps."""
    from treegen.export import export

    tree = Path(__file__).resolve().parent.parent / "generated" / "tree.json"
    fmu = export(tree, "fmu3", tmp_path)[0]
    assert main(["cosim", str(fmu), "--tree", str(tree), "--episodes", "50", "--no-progress",
                 "--report", str(tmp_path / "r.json")]) == 0
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["fmu"]["fmi_version"] == "3.0" and report["match"]["ok"]
    assert report["match"]["max_action_diff"] == 0.0 and len(report["episodes"]) == 50
