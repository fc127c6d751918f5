"""Affine leaves whose laws use a derived feature (pole_urgency = theta + 0.2 theta_dot): the encoding bounds the
rounding of a rounding, every property kind decides, and the exported Python and C are translation-validated,
a one-coefficient mutant in them refuted and a refuted property replayed through both."""

from __future__ import annotations

import dataclasses
import math
import random
from fractions import Fraction

import numpy as np
import pytest
import z3

from test_export_support import STRICT, CBatch, c_compiler, load_python
from treegen import export as export_mod
from treegen import tree as tree_mod
from treegen.tree import Feature, Node, Tree
from treegen.verification.encoding import Box, Domain, FPDomain, bit_blasting_solver
from treegen.verification.program import Composite, law_feature, lower_tree, program_feature_values
from treegen.verification.properties import PairProblem
from treegen.verification.run import verify
from treegen.verification.solve import decide
from treegen.verification.translation import validate_translation
from treegen.verification.pathcheck import validate_path_function

INPUTS = ("x", "theta", "x_dot", "theta_dot")
FEATURES = tuple(Feature(n, ((i, 1.0),)) for i, n in enumerate(INPUTS)) + (
    Feature("pole_urgency", ((1, 1.0), (3, 0.2))),)
PU = 4


def derived_law_tree(pu_coefficient: float = 9.0) -> Tree:
    """IF pole_urgency <= 0 THEN (IF x <= 0.05 THEN clip(-0.1 + 7.6 pu + 0.3 theta_dot) ELSE -1.5)
    ELSE clip(0.8 + c pu + 0.6 x + 1.05 x_dot): constant and affine leaves, laws over the derived feature."""
    nodes = (Node(0, feature=PU, threshold=0.0, left=1, right=2, missing_left=True),
             Node(1, feature=0, threshold=0.05, left=3, right=4),
             Node(2, value=0.8, law=((PU, pu_coefficient), (0, 0.6), (2, 1.05))),
             Node(3, value=-0.1, law=((PU, 7.6), (3, 0.3))),
             Node(4, value=-1.5))
    return Tree(INPUTS, FEATURES, nodes, "force", -3.0, 3.0, {})


def test_a_law_over_a_derived_feature_lowers_to_a_composite_and_one_over_inputs_does_not():
    t = derived_law_tree()
    assert isinstance(law_feature(t, t.nodes[2]), Composite)
    raw = dataclasses.replace(t.nodes[2], law=((0, 0.6), (2, 1.05)))
    assert isinstance(law_feature(t, raw), Feature)
    program = lower_tree(t)
    states = np.random.default_rng(0).uniform(-0.3, 0.3, (500, 4))
    assert np.array_equal(program.predict(states), t.predict(states))  # the program form computes the tree exactly


@pytest.mark.parametrize("seed", range(3))
def test_the_composite_interval_admits_every_float64_execution(seed):
    """At random, cancelling and tiny states, the relaxed query with the inputs, the operands and the law pinned to
    their float64 values is satisfiable: the real float64 execution is a model, as soundness needs."""
    rng = random.Random(seed)
    t = derived_law_tree(rng.choice([9.0, -7.3, 1e-3, 123.456]))
    law = law_feature(t, t.nodes[2])
    for _ in range(12):
        kind = rng.random()
        theta = rng.uniform(-0.2, 0.2) * (1e-300 if kind < 0.2 else 1.0)
        thd = -theta / 0.2 if kind > 0.7 else rng.uniform(-2, 2)  # cancellation in pole_urgency
        state = [rng.uniform(-1, 1), theta, rng.uniform(-1, 1), thd]
        ctx = z3.Context()
        box = Box({n: (v, v) for n, v in zip(INPUTS, state)})
        dom = Domain(ctx, INPUTS, box)
        term = dom.feature(law)
        operand = dom.feature(FEATURES[PU])
        values = program_feature_values([law, FEATURES[PU]], np.array([state]))[0]
        s = z3.Solver(ctx=ctx)
        s.add(*dom.constraints, term.value == z3.RealVal(Fraction(float(values[0])), ctx),
              operand.value == z3.RealVal(Fraction(float(values[1])), ctx))
        assert s.check() == z3.sat, state
        if _ or seed:
            continue  # the exact IEEE check below is bit-blasted (about a second): once is enough
        # and the exact IEEE encoding computes the same float64 as the tree module
        fp = FPDomain(ctx, INPUTS, box)
        s = bit_blasting_solver(ctx)
        s.add(*fp.constraints, z3.Not(z3.fpEQ(fp.feature(law), fp.val(float(values[0])), ctx)))
        assert s.check() == z3.unsat, state


def test_a_one_ulp_law_coefficient_mutant_is_refuted_over_every_float64_input():
    t, mutant = derived_law_tree(), derived_law_tree(math.nextafter(9.0, 10.0))
    out = decide(PairProblem(t, mutant, Box({}, nonfinite=True), 0.0), z3.Context())
    assert out.verdict == "refuted"
    assert t.predict([out.state])[0] != mutant.predict([out.state])[0]
    assert decide(PairProblem(t, derived_law_tree(), Box({}, nonfinite=True), 0.0), z3.Context()).verdict == "proved"


SPEC = """
description = "every property kind on a tree whose laws use pole_urgency"

[[property]]
name = "bounds"
kind = "output_bounds"
nonfinite = true

[[property]]
name = "leaning-right-pushes-right"
kind = "sign"
claim = "force >= 0"
box = {{ x = [-0.04, 0.04], theta = [0.05, 0.2], x_dot = [-0.1, 0.1], theta_dot = [0.0, 1.0] }}

[[property]]
name = "leaning-left-pushes-right"
kind = "sign"
expect = "refuted"
claim = "force >= 0"
box = {{ x = [-0.04, 0.04], theta = [-0.2, -0.05], x_dot = [-0.1, 0.1], theta_dot = [-1.0, 0.0] }}

[[property]]
name = "urgency-threshold"
kind = "threshold"
feature = "pole_urgency"
direction = "above"
claim = "force > 0"
box = {{ x = [-0.1, 0.1], theta = [-0.2, 0.2], x_dot = [-0.1, 0.1], theta_dot = [-1.0, 1.0] }}

[[property]]
name = "urgency-at-most"
kind = "threshold"
feature = "pole_urgency"
direction = "below"
claim = "force < 0"
at_most = -0.01
expect = "refuted"
box = {{ x = [-0.1, 0.1], theta = [-0.2, 0.2], x_dot = [-0.1, 0.1], theta_dot = [-1.0, 1.0] }}

[[property]]
name = "the-law-it-was-written-from"
kind = "equivalence"
law = {{ bias = 0.8, coefficients = {{ x = 0.6, theta = 9.0, x_dot = 1.05, theta_dot = 1.8 }} }}
tolerance = 1e-9
box = {{ x = [-0.1, 0.1], theta = [0.05, 0.2], x_dot = [-0.1, 0.1], theta_dot = [0.0, 1.0] }}

[[property]]
name = "a-steeper-law"
kind = "equivalence"
expect = "refuted"
law = {{ bias = 0.8, coefficients = {{ x = 0.6, theta = 9.1, x_dot = 1.05, theta_dot = 1.8 }} }}
tolerance = 1e-9
box = {{ x = [-0.1, 0.1], theta = [0.05, 0.2], x_dot = [-0.1, 0.1], theta_dot = [0.0, 1.0] }}

[[property]]
name = "same-as-the-one-ulp-mutant"
kind = "equivalence"
expect = "refuted"
other = "{mutant}"
tolerance = 0.0
box = {{ x = [-0.1, 0.1], theta = [0.05, 0.2], x_dot = [-0.1, 0.1], theta_dot = [0.0, 1.0] }}

[[property]]
name = "same-as-itself"
kind = "equivalence"
other = "{same}"
tolerance = 0.0
nonfinite = true
"""


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """The tree file, its Python and C exports, and the one-ulp mutant tree file."""
    root = tmp_path_factory.mktemp("derived")
    path = root / "tree.json"
    tree_mod.save(derived_law_tree(), path)
    tree_mod.save(derived_law_tree(math.nextafter(9.0, 10.0)), root / "mutant.json")
    tree_mod.save(derived_law_tree(), root / "same.json")
    export_mod.export(path, "py", root / "gen" / "py")
    export_mod.export(path, "c", root / "gen" / "c")
    return root


def test_every_property_kind_decides_and_refutations_replay_in_python_and_c(exported):
    c_compiler()
    spec = exported / "spec.toml"
    spec.write_text(SPEC.format(mutant="mutant.json", same="same.json"))
    report = verify(exported / "tree.json", [spec], generated=exported / "gen", log=lambda line: None)
    verdicts = {p["name"]: p["verdict"] for p in report["properties"]}
    assert all(p["as_expected"] for p in report["properties"]), verdicts
    assert report["ok"]
    refuted = [p for p in report["properties"] if p["verdict"] == "refuted" and p["kind"] != "translation"]
    assert len(refuted) == 4
    for p in refuted:
        replay = p["replay"]
        assert {k.split(":")[0] for k in replay} == {"tree", "py", "c"}, replay
        assert all(v["reproduces"] for v in replay.values())
    thr = next(p for p in report["properties"] if p["name"] == "urgency-threshold")["threshold"]
    assert thr["certificate"] == "proved" and 0.0 <= thr["certified"] < 1e-30  # the split at pole_urgency 0
    translation = [p for p in report["properties"] if p["kind"] == "translation"]
    assert len(translation) == 4 and all(p["verdict"] == "proved" for p in translation)


@pytest.mark.parametrize("language", ["py", "c"])
def test_a_law_coefficient_mutant_in_the_exported_code_is_refuted_and_replays(exported, tmp_path, language):
    t = tree_mod.load(exported / "tree.json")
    moved = repr(math.nextafter(9.0, 10.0))
    if language == "py":
        text = (exported / "gen" / "py" / "treegen_controller.py").read_text()
        old = "return clip(0.8 + 9.0 * pole_urgency"
        assert text.count(old) == 1
        broken = tmp_path / "treegen_controller.py"
        broken.write_text(text.replace(old, old.replace("9.0", moved)))
        act = load_python(broken, "derived_mutant").act
    else:
        c_compiler()
        text = (exported / "gen" / "c" / "treegen_controller.c").read_text()
        old = "rounded(9.0 * pole_urgency)"
        assert text.count(old) == 1
        broken = tmp_path / "treegen_controller.c"
        broken.write_text(text.replace(old, old.replace("9.0", moved)))
        (tmp_path / "treegen_controller.h").write_bytes((exported / "gen" / "c" / "treegen_controller.h").read_bytes())
        batch = CBatch(broken, t, tmp_path, STRICT + ["-O2"], "derived")
        act = lambda s: batch.act(np.array([s]))[0]  # noqa: E731
    report = validate_translation(t, broken, language)
    assert report["verdict"] == "refuted", report
    state = [report["counterexample"]["inputs"][n] for n in INPUTS]
    assert float(act(state)) != float(t.predict([state])[0])  # the compiled / imported mutant really differs
    assert validate_path_function(t, broken, language)["verdict"] == "proved"  # its path is unchanged


def test_the_rlimit_budget_grows_with_the_tree_and_ends_a_query_as_unknown_budget():
    from treegen.verification.query import rlimit_budget

    t, mutant = derived_law_tree(), derived_law_tree(math.nextafter(9.0, 10.0))
    problem = PairProblem(t, mutant, Box({}, nonfinite=True), 0.0)
    assert problem.size() == 2 * len(lower_tree(t).nodes)
    assert rlimit_budget(problem.size()) < rlimit_budget(10 * problem.size())
    out = decide(problem, z3.Context(), rlimit=1000)  # far below what the first query needs
    assert out.verdict == "unknown (budget)" and "rlimit" in out.note
    assert out.queries[0]["rlimit_budget"] == 1000 and out.queries[0]["limit"] == "rlimit"
    full = decide(problem, z3.Context())
    assert full.verdict == "refuted" and full.queries[0]["rlimit_budget"] == rlimit_budget(problem.size())


def test_output_bounds_are_decided_leaf_by_leaf():
    from treegen.verification.properties import BoundsProblem

    t = derived_law_tree()
    whole = Box({}, nonfinite=True)
    own = BoundsProblem(t, whole, -3.0, 3.0)
    assert own.bad_leaves == [] and "7 constant outputs" in own.method and "2 law values" in own.method
    assert decide(own, z3.Context()).verdict == "proved"
    # narrower bounds: the constant leaf -1.5 is outside [-1, 3] as a fact of the file, and the laws' clips no longer
    # keep them inside [-1, 1]: those leaves go to Z3 and each is refuted with a state that really reaches them
    narrow = BoundsProblem(t, whole, -1.0, 3.0)
    leaf_of = {nd.id: nd.origin for nd in lower_tree(t).nodes}
    assert {leaf_of[k] for k in narrow.bad_leaves} == {2, 3, 4}
    out = decide(narrow, z3.Context())
    assert out.verdict == "refuted" and not -1.0 <= t.predict([out.state])[0] <= 3.0
    box = Box({"x": (-0.1, 0.1), "theta": (0.05, 0.2), "x_dot": (-0.1, 0.1), "theta_dot": (0.0, 1.0)})
    out = decide(BoundsProblem(t, box, -3.0, 2.0), z3.Context())  # leaf 2's law passes 2 in this box
    assert out.verdict == "refuted" and t.predict([out.state])[0] > 2.0


def test_a_static_local_in_an_inlined_c_function_is_refused(exported, tmp_path):
    from treegen.errors import TreegenError

    c_compiler()
    text = (exported / "gen" / "c" / "treegen_controller.c").read_text()
    old = "static double clip(double law, double nan_value)\n{\n"
    assert text.count(old) == 1
    odd = tmp_path / "treegen_controller.c"
    odd.write_text(text.replace(old, old + "    static double calls = 0.0;\n    calls = calls + 1.0;\n"))
    (tmp_path / "treegen_controller.h").write_bytes((exported / "gen" / "c" / "treegen_controller.h").read_bytes())
    with pytest.raises(TreegenError, match="static local"):
        validate_translation(tree_mod.load(exported / "tree.json"), odd, "c")
