"""Translation validation: Z3 proves the committed generated/ sources equal generated/tree.json, and refutes
hand-broken copies with a counterexample the tree module and the broken code really disagree on."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from test_export_support import GENERATED, STRICT, CBatch, c_compiler, load_python
from treegen import tree as tree_mod
from treegen.errors import TreegenError
from treegen.verification.translation import validate_translation

TREE = GENERATED / "tree.json"
PY = GENERATED / "py" / "treegen_controller.py"
C = GENERATED / "c" / "treegen_controller.c"


@pytest.fixture(scope="module")
def tree():
    return tree_mod.load(TREE)


def _check_report(report):
    assert set(report) >= {"property", "verdict", "counterexample", "seconds", "rlimit"}
    assert report["seconds"] >= 0 and isinstance(report["rlimit"], int)


@pytest.mark.parametrize("path, language", [(PY, "py"), (C, "c")])
def test_generated_sources_are_proved_equal_to_the_tree(tree, path, language):
    if language == "c":
        c_compiler()
    report = validate_translation(tree, path, language)
    _check_report(report)
    assert report["verdict"] == "proved", report
    assert report["counterexample"] is None and "NaN and +-inf" in report["property"]


def test_a_tree_file_path_is_accepted(tree):
    assert validate_translation(TREE, PY, "python")["verdict"] == "proved"


def _node(tree, raw: bool):
    """An internal node testing a raw input (raw=True) or the derived feature."""
    return next(nd for nd in tree.nodes if not nd.is_leaf and (len(tree.features[nd.feature].terms) == 1) == raw
                and tree.features[nd.feature].bias == 0.0)


def _break(text: str, nd, step) -> str:
    """The source with one node's bound moved by one float64 step."""
    bound = tree_mod.float32_le_bound(nd.threshold)
    old = f"> {bound!r}" if nd.missing_left else f"<= {bound!r}"
    moved = step(bound)
    assert text.count(old + ":") + text.count(old + ")") == 1, old
    return text.replace(old, old.replace(repr(bound), repr(moved)), 1)


def _disagree(tree, act, inputs: dict) -> bool:
    state = [inputs[name] for name in tree.inputs]
    a, b = tree.predict([state])[0], act(state)
    return not (a == b or (math.isnan(a) and math.isnan(b)))


@pytest.mark.parametrize("raw", [True, False], ids=["raw-input node", "derived-feature node"])
def test_a_threshold_one_step_off_is_refuted_in_python(tree, tmp_path, raw):
    nd = _node(tree, raw)
    broken = tmp_path / "treegen_controller.py"
    broken.write_text(_break(PY.read_text(), nd, lambda b: math.nextafter(b, math.inf)))
    report = validate_translation(tree, broken, "py")
    _check_report(report)
    assert report["verdict"] == "refuted", report
    cex = report["counterexample"]
    module = load_python(broken, f"broken_{raw}")
    assert _disagree(tree, module.act, cex["inputs"])
    assert cex["tree"] == tree.predict([[cex["inputs"][n] for n in tree.inputs]])[0]
    assert cex["code"] == module.act([cex["inputs"][n] for n in tree.inputs])


@pytest.mark.parametrize("raw", [True, False], ids=["raw-input node", "derived-feature node"])
def test_a_threshold_one_step_off_is_refuted_in_c(tree, tmp_path, raw):
    c_compiler()
    nd = _node(tree, raw)
    folder = tmp_path / "c"
    folder.mkdir()
    shutil.copy(C.with_suffix(".h"), folder)
    broken = folder / C.name
    broken.write_text(_break(C.read_text(), nd, lambda b: math.nextafter(b, -math.inf)))
    report = validate_translation(tree, broken, "c")
    assert report["verdict"] == "refuted", report
    batch = CBatch(broken, tree, tmp_path, STRICT + ["-O2"], "broken")
    assert _disagree(tree, lambda s: batch.act(np.array([s]))[0], report["counterexample"]["inputs"])


def test_nan_routed_to_the_wrong_side_is_refuted_with_a_nan_counterexample(tree, tmp_path):
    nd = next(nd for nd in tree.nodes if not nd.is_leaf and nd.missing_left)
    bound = repr(tree_mod.float32_le_bound(nd.threshold))
    var = tree.features[nd.feature].name
    text = PY.read_text()
    old = f"if not {var} > {bound}:"
    assert text.count(old) == 1
    broken = tmp_path / "nan_right.py"
    broken.write_text(text.replace(old, f"if {var} <= {bound}:"))  # same for numbers, NaN now goes right
    report = validate_translation(tree, broken, "py")
    assert report["verdict"] == "refuted"
    inputs = report["counterexample"]["inputs"]
    assert any(math.isnan(v) for v in inputs.values())
    assert _disagree(tree, load_python(broken, "nan_right").act, inputs)


def test_a_changed_leaf_value_is_refuted(tree, tmp_path):
    leaf = tree.leaves[5]
    text = PY.read_text()
    old = f"return {leaf.value!r}  # leaf {leaf.id}:"
    assert text.count(old) == 1
    broken = tmp_path / "leaf.py"
    broken.write_text(text.replace(old, f"return {math.nextafter(leaf.value, 0.0)!r}  # leaf {leaf.id}:"))
    report = validate_translation(tree, broken, "py")
    assert report["verdict"] == "refuted"
    assert _disagree(tree, load_python(broken, "leaf_changed").act, report["counterexample"]["inputs"])


def test_rewritten_but_equal_code_is_still_proved(tree, tmp_path):
    """The proof is about the function, not the text: spelling the derived feature another way keeps it proved."""
    text = PY.read_text()
    f = next(f for f in tree.features if len(f.terms) == 2)
    (i, _), (j, c) = f.terms
    old = f"{f.name} = {tree.inputs[i]} + {c!r} * {tree.inputs[j]}  # feature"  # the line in act()
    assert text.count(old) == 1
    rewritten = tmp_path / "rewritten.py"
    rewritten.write_text(text.replace(old, f"{f.name} = 0.0 + {tree.inputs[i]} * 1.0 - -{c!r} * {tree.inputs[j]}  #"))
    assert validate_translation(tree, rewritten, "py")["verdict"] == "proved"


@pytest.mark.parametrize("snippet, message", [("while True:\n        pass\n    ", "outside the subset"),
                                              ("import os\n    ", "outside the subset")])
def test_code_outside_the_emitted_subset_is_an_error(tree, tmp_path, snippet, message):
    text = PY.read_text().replace('"""The tree\'s action for one observation."""\n    ',
                                  '"""The tree\'s action for one observation."""\n    ' + snippet, 1)
    odd = tmp_path / "odd.py"
    odd.write_text(text)
    with pytest.raises(TreegenError, match=message):
        validate_translation(tree, odd, "py")


def test_bad_arguments_are_errors(tree, tmp_path):
    with pytest.raises(TreegenError, match="unknown language"):
        validate_translation(tree, PY, "rust")
    with pytest.raises(TreegenError, match="no such"):
        validate_translation(tree, tmp_path / "missing.py", "py")
