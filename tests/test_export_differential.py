"""The differential test: scikit-learn, the tree module, the Python export, the compiled C (several compiler
settings) and the FMU through fmpy pick the same action on 100k random states, on every node's threshold
neighbourhood, on NaN/+-inf/overflowing inputs, and on states where a fused multiply-add would change a split."""

from __future__ import annotations

import ctypes
import platform
import re

import numpy as np
import pytest

from test_export_support import (CBatch, F32_MAX, STRICT, cpu_has_fma, fma_sensitive_states, fmu_platform,
                                 load_python, random_states, same, special_states, threshold_states)
from treegen import tree as tree_mod
from treegen.export import export

N_RANDOM = 100_000


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """A depth-7 scikit-learn tree fitted here (with NaN in its training data, so both missing sides occur),
    read into a tree file, and exported in every format from that file."""
    from sklearn.tree import DecisionTreeRegressor

    from treegen.features import build
    from treegen.sklearn_reader import tree_from_sklearn

    rng = np.random.default_rng(7)
    states = random_states(rng, 20_000)
    features = build("pole_urgency")
    x = tree_mod.feature_values(features, states)
    y = np.clip(20.0 * x[:, 4] + 0.3 * states[:, 0] + 0.5 * states[:, 2], -3.0, 3.0)
    x[rng.random(x.shape) < 0.03] = np.nan
    model = DecisionTreeRegressor(max_depth=7, random_state=0).fit(x, y)
    out = tmp_path_factory.mktemp("differential")
    tree_path = out / "tree.json"
    tree_mod.save(tree_from_sklearn(model, features, provenance={"source": "differential test"}), tree_path)
    tree = tree_mod.load(tree_path)
    sides = {nd.missing_left for nd in tree.nodes if not nd.is_leaf}
    assert sides == {True, False}, "the fixture must route NaN both ways"
    fmu_platform()
    paths = {fmt: export(tree_path, fmt, out / fmt) for fmt in ("py", "c", "fmu")}
    return {"model": model, "features": features, "tree": tree, "dir": out, "paths": paths}


@pytest.fixture(scope="module")
def cases(fitted):
    tree = fitted["tree"]
    rng = np.random.default_rng(11)
    groups = {
        "random": random_states(rng, N_RANDOM),
        "thresholds": threshold_states(tree, rng),
        "special": special_states(tree, rng),
        "fma": fma_sensitive_states(tree, rng),
    }
    assert len(groups["thresholds"]) >= 7 * sum(not nd.is_leaf for nd in tree.nodes)
    assert len(groups["fma"]) > 20, "no states where contraction would change a split were found"
    states = np.concatenate(list(groups.values()))
    return {"groups": groups, "states": states, "expected": tree.predict(states)}


def _mismatches(got, expected, states, label):
    bad = ~same(got, expected)
    first = states[bad][:3].tolist()
    return f"{label}: {int(bad.sum())} mismatches of {len(states)}; first states {first}"


def test_threshold_states_sit_exactly_on_the_values(fitted, cases):
    """The neighbourhood states really hit each node's values (so the comparison is tested where it matters)."""
    tree = fitted["tree"]
    values = tree.feature_values(cases["groups"]["thresholds"])
    nd = next(nd for nd in tree.nodes if not nd.is_leaf)
    bound = tree_mod.float32_le_bound(nd.threshold)
    assert (values[:, nd.feature] == bound).any() and (values[:, nd.feature] == nd.threshold).any()


def test_scikit_learn_agrees_with_the_tree_module(fitted, cases):
    """scikit-learn on every state it accepts (it refuses +-inf and values beyond float32)."""
    x = tree_mod.feature_values(fitted["features"], cases["states"])
    with np.errstate(invalid="ignore"):
        accepted = np.all(np.isnan(x) | (np.abs(x) <= F32_MAX), axis=1)
    assert accepted.sum() >= N_RANDOM
    with np.errstate(invalid="ignore"):  # its input check sums NaN
        got = fitted["model"].predict(x[accepted])
    bad = ~same(got, cases["expected"][accepted])
    assert not bad.any(), _mismatches(got, cases["expected"][accepted], cases["states"][accepted], "scikit-learn")


def test_python_export_agrees(fitted, cases):
    module = load_python(fitted["paths"]["py"][0], "differential_controller")
    got = np.array([module.act(s) for s in cases["states"].tolist()])
    assert not (~same(got, cases["expected"])).any(), _mismatches(got, cases["expected"], cases["states"], "py act")


def test_python_explain_follows_the_tree_module(fitted, cases):
    """explain() ends in the same leaf as act() and lists the same nodes and branches as Tree.decision_path."""
    module = load_python(fitted["paths"]["py"][0], "differential_explain")
    tree = fitted["tree"]
    states = np.concatenate([cases["groups"]["thresholds"], cases["groups"]["special"],
                             cases["groups"]["random"][:2000]])
    for s in states.tolist():
        mine, ref = module.explain(s), tree.decision_path(s)
        assert [(p["node"], p.get("branch"), p.get("test")) for p in mine] == \
               [(p["node"], p.get("branch"), p.get("test")) for p in ref], s
        assert mine[-1]["value"] == module.act(s) == ref[-1]["value"]


C_SETTINGS = {
    "O0": ["-O0"],
    "O2_strict": ["-O2"],
    "O3": ["-O3"],
    "O2_no_contract": ["-O2", "-ffp-contract=off"],
}


@pytest.mark.parametrize("setting", sorted(C_SETTINGS))
def test_c_export_agrees(fitted, cases, setting):
    """The C, compiled with -std=c99 -Wall -Wextra -Werror -pedantic and each optimisation setting."""
    tree = fitted["tree"]
    c_file = next(p for p in fitted["paths"]["c"] if p.suffix == ".c")
    batch = CBatch(c_file, tree, fitted["dir"], STRICT + C_SETTINGS[setting], setting)
    got = batch.act(cases["states"])
    assert not (~same(got, cases["expected"])).any(), _mismatches(got, cases["expected"], cases["states"], setting)
    leaves, longest = batch.leaves(cases["states"])
    assert (leaves == tree.apply(cases["states"])).all(), f"{setting}: the path function ends in another leaf"
    assert longest <= tree.depth + 1


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64") or not cpu_has_fma(),
                    reason="needs an x86-64 CPU with FMA to run code built with -mfma")
def test_c_export_is_pinned_against_fma_contraction(fitted, cases):
    """Built as GNU C with -mfma -ffp-contract=fast the pinned source still agrees; the same source with its pin
    removed does not (so the fma states really are sensitive and the pin is what holds them)."""
    tree = fitted["tree"]
    c_file = next(p for p in fitted["paths"]["c"] if p.suffix == ".c")
    fused = ["-std=gnu99", "-O3", "-mfma", "-ffp-contract=fast"]
    batch = CBatch(c_file, tree, fitted["dir"], fused, "fused")
    got = batch.act(cases["states"])
    assert not (~same(got, cases["expected"])).any(), _mismatches(got, cases["expected"], cases["states"], "fused")

    text = c_file.read_text()
    unpinned = re.sub(r"#if defined\(__clang__\)\n#pragma STDC FP_CONTRACT OFF\n.*?#endif\n", "", text, flags=re.S)
    assert unpinned != text
    copy = fitted["dir"] / "unpinned" / c_file.name
    copy.parent.mkdir(exist_ok=True)
    copy.write_text(unpinned)
    (copy.parent / c_file.with_suffix(".h").name).write_text(c_file.with_suffix(".h").read_text())
    loose = CBatch(copy, tree, copy.parent, fused, "unpinned").act(cases["groups"]["fma"])
    assert (~same(loose, tree.predict(cases["groups"]["fma"]))).any()


def test_fmu_through_fmpy_agrees(fitted, cases):
    """Every state through the FMU's fmi2SetReal / fmi2GetReal as loaded by fmpy's FMU2Slave, a doStep between
    states: the output answers the inputs just set, with no step of delay."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    tree = fitted["tree"]
    fmu_path = fitted["paths"]["fmu"][0]
    md = read_model_description(fmu_path)
    unzipped = extract(fmu_path, unzipdir=str(fitted["dir"] / "fmu_unzipped"))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="differential")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    n = len(tree.inputs)
    vr_in = (ctypes.c_uint * n)(*range(1, n + 1))
    vr_out = (ctypes.c_uint * 1)(0)
    values, out = (ctypes.c_double * n)(), (ctypes.c_double * 1)()
    got = np.empty(len(cases["states"]))
    try:
        for k, s in enumerate(cases["states"].tolist()):
            values[:] = s
            assert fmu.fmi2SetReal(fmu.component, vr_in, n, values) == 0
            assert fmu.fmi2GetReal(fmu.component, vr_out, 1, out) == 0
            got[k] = out[0]
            assert fmu.fmi2DoStep(fmu.component, 0.04 * k, 0.04, 1) == 0
        fmu.terminate()
    finally:
        fmu.freeInstance()
    assert not (~same(got, cases["expected"])).any(), _mismatches(got, cases["expected"], cases["states"], "fmu")
