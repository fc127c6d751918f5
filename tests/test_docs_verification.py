"""The numbers and claims docs/VERIFICATION.md and generated/README.md make about the shipped files, held against
the files (or a quick run of the code) that produced them."""

from __future__ import annotations

import re
import sys

import pytest

from test_export_support import GENERATED, ROOT
from treegen import tree as tree_mod

VERIFICATION = (ROOT / "docs" / "VERIFICATION.md").read_text()
GENERATED_README = (GENERATED / "README.md").read_text()


def _bench():
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        import bench_verify
    finally:
        sys.path.remove(str(ROOT / "bench"))
    return bench_verify


def test_generated_readme_describes_the_shipped_tree(tmp_path):
    from treegen.export import export

    tree = tree_mod.load(GENERATED / "tree.json")
    n = int(re.search(r"all (\d+) leaves of this default tree are affine", GENERATED_README).group(1))
    assert n == len(tree.leaves) and all(nd.is_affine for nd in tree.leaves)
    minimal, rules = (int(x.replace(",", "")) for x in
                      re.search(r"the default tree's C: ([\d,]+) bytes instead of ([\d,]+)", GENERATED_README).groups())
    assert rules == (GENERATED / "c" / "treegen_controller.c").stat().st_size
    source = next(p for p in export(GENERATED / "tree.json", "c", tmp_path / "c") if p.suffix == ".c")
    assert minimal == source.stat().st_size


def test_the_round1_tree_is_named_wherever_its_128_leaves_are():
    for line in VERIFICATION.splitlines():
        if re.search(r"128[- ](constant )?leaf|128 constant leaves", line):
            assert "round-1" in line.lower() or "round1" in line, line


def test_the_mutant_figure_counts_the_bench_mutants_of_the_shipped_tree():
    caught, total = map(int, re.search(r"\*\*(\d+) of (\d+) caught on `generated/tree.json`\*\*", VERIFICATION).groups())
    mutants = _bench().mutants(tree_mod.load(GENERATED / "tree.json"))
    assert total == len(mutants) and 0 <= caught <= total
    for name in mutants:  # each mutant the table lists is one the bench makes
        assert f"| {name} |" in VERIFICATION, name


def test_the_affine_rows_name_the_bench_trees_node_counts():
    rows = re.findall(r"\| depth (\d+), affine(?:, (\d+) inputs)? \| ([\d,]+) \|", VERIFICATION)
    assert len(rows) >= 4
    bench = _bench()
    # An affine tree is its constant tree's partition with laws in the leaves (fit_affine_leaves keeps every node),
    # so each row's count is the constant tree's; the first row shows the affine fit keeps it on the bench's data.
    # The laws are a third of the fitting time, and this keeps the test to one.
    for i, (depth, inputs, nodes) in enumerate(rows):
        tree = bench.deep_tree(int(depth), leaves="constant", inputs=int(inputs or 4), n=200_000)
        assert len(tree.nodes) == int(nodes.replace(",", "")), (depth, inputs)
        if i == 0:
            affine = bench.deep_tree(int(depth), leaves="affine", inputs=int(inputs or 4), n=200_000)
            assert [(nd.feature, nd.threshold, nd.left, nd.right) for nd in affine.nodes] == \
                [(nd.feature, nd.threshold, nd.left, nd.right) for nd in tree.nodes], (depth, inputs)
            assert any(nd.law for nd in affine.leaves), (depth, inputs)


@pytest.mark.parametrize("name", ["urgency-threshold-right", "urgency-threshold-left"])
def test_the_certified_thresholds_cited_are_the_shipped_trees(name):
    from treegen.verification import spec as spec_mod
    from treegen.verification.replay import Replayers
    from treegen.verification.run import check_property

    tree = tree_mod.load(GENERATED / "tree.json")
    prop = next(p for p in spec_mod.load_spec(ROOT / "verify" / "default.toml").properties if p.name == name)
    spec_mod.bind(prop, tree)
    replayers = Replayers(None, len(tree.inputs))
    try:
        res = check_property(prop, tree, replayers)
    finally:
        replayers.close()
    assert res["verdict"] == "proved" and repr(res["threshold"]["certified"]) in VERIFICATION
    assert ("no witness or gap" in VERIFICATION) == (res["threshold"].get("witness") is None)


def test_the_c_products_cited_are_the_shipped_c():
    """Every `rounded(COEFFICIENT * INPUT)` docs/VERIFICATION.md quotes is in the exported generated/ C."""
    source = (GENERATED / "c" / "treegen_controller.c").read_text()
    cited = re.findall(r"rounded\((-?[0-9][0-9.e-]* \* \w+)\)", VERIFICATION)
    assert cited
    for product in cited:
        assert f"rounded({product})" in source, product
