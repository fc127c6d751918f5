"""The exporters: number and name policy, generated/ is not stale, emitted code is standalone and strict-clean,
unusual trees export correctly, names that would inject code are refused with nothing written."""

from __future__ import annotations

import array
import ast
import collections
import io
import json
import math
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from conftest import run_without_heavy_imports
from test_export_support import (EXTRA_WARNINGS, GENERATED, SAMPLE_TREE, STRICT, CBatch, c_compiler, fmu_platform,
                                 load_python, node_values, random_states, same, special_states, threshold_states)
from treegen import __version__
from treegen import tree as tree_mod
from treegen.cli import main as cli_main
from treegen.errors import TreegenError
from treegen.export import export, render
from treegen.export.formatting import identifier, number
from treegen.export.regenerate import COMMENTS as REGENERATE_COMMENTS
from treegen.export.regenerate import regenerate


# --- the one formatting policy ------------------------------------------------------------------------------
def test_number_prints_every_float_exactly():
    rng = np.random.default_rng(0)
    bits = rng.integers(0, 2**63, size=20_000, dtype=np.uint64) | (rng.integers(0, 2, 20_000, dtype=np.uint64) << 63)
    values = [v for v in bits.view(np.float64).tolist() if math.isfinite(v)]
    values += [0.0, -0.0, 5e-324, -5e-324, 1.0, 1e16, 1e-5, 0.1, float(np.finfo(np.float32).max), 1.7976931348623157e308]
    for v in values:
        text = number(v)
        assert float(text) == v and math.copysign(1.0, float(text)) == math.copysign(1.0, v)
        assert "." in text or "e" in text  # a double literal in C, never an int


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan])
def test_number_refuses_non_finite(bad):
    with pytest.raises(TreegenError, match="non-finite"):
        number(bad)


@pytest.mark.parametrize("name", ["x */ int y; /*", "theta\nabort();", "a b", "", "9lives", "_hidden", "x-y",
                                  "\u03b8", "while", "double", "obs", "a" * 64, 'q"uote', "x;", "__init__",
                                  "DBL_MAX", "FLT_EVAL_METHOD", "fmi2GetReal", "MODEL_GUID"])
def test_unsafe_names_are_refused(name):
    with pytest.raises(TreegenError, match="name"):
        identifier(name, "field 'inputs[0]'")


def _tree_with(**changes) -> tree_mod.Tree:
    d = json.loads(SAMPLE_TREE.read_text())
    for key, value in changes.items():
        if key == "input0":
            d["inputs"][0] = value
            for f in d["features"]:
                for term in f["terms"]:
                    if term["input"] == "x":
                        term["input"] = value
        elif key == "feature4":
            d["features"][4]["name"] = value
        elif key == "action":
            d["action"]["name"] = value
    return tree_mod.from_dict(d)


@pytest.mark.parametrize("change", [{"input0": "x */ system(1); /*"},  # a newline in a name: refused at load
                                    {"feature4": "u */ evil /*"}, {"feature4": "u\"); import os; (\""},
                                    {"action": "force</ScalarVariable>"}, {"action": "x"},
                                    {"input0": "TREEGEN_CONTROLLER_N_INPUTS"}])
@pytest.mark.parametrize("fmt", ["py", "c", "fmu"])
def test_injecting_tree_files_are_refused_and_nothing_is_written(tmp_path, change, fmt):
    tree_path = tmp_path / "tree.json"
    tree_mod.save(_tree_with(**change), tree_path)
    out = tmp_path / "out"
    with pytest.raises(TreegenError) as err:
        export(tree_path, fmt, out)
    assert str(tree_path) in str(err.value) or "action" in str(err.value)
    assert not out.exists()


@pytest.mark.parametrize("name", ["evil */ x", "a\nb", "os.system", "int", "../escape"])
def test_injecting_export_names_are_refused(tmp_path, name):
    with pytest.raises(TreegenError, match="export name"):
        export(SAMPLE_TREE, "c", tmp_path / "out", name=name)
    assert not (tmp_path / "out").exists()


def test_float32_bound_equals_the_float32_rule_around_every_threshold():
    """float32(v) <= t  <=>  v <= float32_le_bound(t), at and around the thresholds of the shipped trees."""
    for path in (SAMPLE_TREE, GENERATED / "tree.json"):
        t = tree_mod.load(path)
        for nd in t.nodes:
            if nd.is_leaf:
                continue
            bound = tree_mod.float32_le_bound(nd.threshold)
            for v in node_values(nd.threshold):
                assert (float(np.float32(v)) <= nd.threshold) == (v <= bound), (nd.threshold, v)


# --- generated/ ---------------------------------------------------------------------------------------------
def test_generated_is_not_stale():
    """Re-exporting generated/tree.json gives byte-identical text; the FMU's text members are identical too."""
    tree = tree_mod.load(GENERATED / "tree.json")
    hint = "generated/ is stale: run python -m treegen.export.regenerate"
    for fmt in ("py", "c"):
        for file_name, data in render(tree, fmt, comments=REGENERATE_COMMENTS).items():
            assert (GENERATED / fmt / file_name).read_bytes() == data, f"{fmt}/{file_name}: {hint}"
    fmu_platform()
    for fmt in ("fmu", "fmu3"):
        fresh = zipfile.ZipFile(io.BytesIO(render(tree, fmt, comments=REGENERATE_COMMENTS)["treegen_controller.fmu"]))
        committed = zipfile.ZipFile(GENERATED / fmt / "treegen_controller.fmu")
        assert sorted(fresh.namelist()) == sorted(committed.namelist()), hint
        for member in fresh.namelist():
            if not member.startswith("binaries/"):
                assert fresh.read(member) == committed.read(member), f"{fmt} {member}: {hint}"


def test_generated_readme_documents_the_regenerate_command():
    text = (GENERATED / "README.md").read_text()
    assert "python -m treegen.export.regenerate" in text


def test_regenerate_writes_every_format_into_its_folder(tmp_path):
    fmu_platform()
    (tmp_path / "tree.json").write_bytes(SAMPLE_TREE.read_bytes())
    written = regenerate(tmp_path)
    assert sorted(p.relative_to(tmp_path).as_posix() for p in written) == [
        "c/treegen_controller.c", "c/treegen_controller.h", "fmu/treegen_controller.fmu",
        "fmu3/treegen_controller.fmu", "py/treegen_controller.py"]
    again = {p: p.read_bytes() for p in written if p.suffix != ".fmu"}
    regenerate(tmp_path)
    assert all(p.read_bytes() == data for p, data in again.items())


@pytest.mark.parametrize("member", ["py/treegen_controller.py", "c/treegen_controller.c", "c/treegen_controller.h"])
def test_headers_name_the_tree_hash_and_version(member):
    tree = tree_mod.load(GENERATED / "tree.json")
    head = (GENERATED / member).read_text().splitlines()[0]
    assert tree.sha256 in head and f"treegen {__version__}" in head


def test_comments_read_as_if_then_rules():
    from test_export_support import round1_export  # constant leaves: the rule is the value

    text = (round1_export() / "py" / "treegen_controller.py").read_text()
    tree = tree_mod.load(round1_export() / "tree.json")
    root = tree.nodes[0]
    name = tree.features[root.feature].name
    assert f"# node 0: IF {name} <= {root.threshold!r}" in text
    leaf = tree.leaves[0]
    assert f"# leaf {leaf.id}: THEN {tree.action_name} = {leaf.value!r}" in text


# --- the Python export ----------------------------------------------------------------------------------------
def test_python_export_imports_nothing_and_runs_isolated(tmp_path):
    """No import statement at all, and it runs under `python -I -S` from an empty folder."""
    source = GENERATED / "py" / "treegen_controller.py"
    module = ast.parse(source.read_text())
    assert not [n for n in ast.walk(module) if isinstance(n, (ast.Import, ast.ImportFrom))]
    script = ("import importlib.util as u; s = u.spec_from_file_location('m', %r); m = u.module_from_spec(s); "
              "s.loader.exec_module(m); print(repr(m.act([0.0, 0.05, 0.0, 0.0])))" % str(source))
    proc = subprocess.run([sys.executable, "-I", "-S", "-c", script], capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    expected = tree_mod.load(GENERATED / "tree.json").predict([[0.0, 0.05, 0.0, 0.0]])[0]
    assert float(proc.stdout) == expected


def test_python_act_reads_any_sequence_as_float64():
    module = load_python(GENERATED / "py" / "treegen_controller.py", "gen_py_any")
    tree = tree_mod.load(GENERATED / "tree.json")
    s = [0.01, -0.02, 0.3, 0.1]
    expected = tree.predict([s])[0]
    assert module.act(s) == module.act(tuple(s)) == module.act(np.array(s)) == expected
    assert module.act(np.array([s, s])[1]) == module.act(array.array("d", s)) == expected
    assert module.act(collections.deque(s)) == module.act(memoryview(array.array("d", s))) == expected
    assert module.act(np.array(s, dtype=np.float32)) == tree.predict([np.array(s, dtype=np.float32)])[0]
    assert module.act([np.float32(v) for v in s]) == tree.predict([np.array(s, dtype=np.float32)])[0]
    with pytest.raises(TypeError):  # a 1 x 4 array is not one observation
        module.act(np.array([s]))


def test_python_explain_reads_as_rules():
    module = load_python(GENERATED / "py" / "treegen_controller.py", "gen_py_explain")
    path = module.explain([0.0, 0.05, 0.0, 0.0])
    assert path[-1]["leaf"] and path[-1]["rule"].startswith("THEN force = ")
    assert all(p["rule"].startswith("IF ") for p in path[:-1])
    nan_path = module.explain([math.nan] * 4)
    assert all(p["test"] == "missing" and "is NaN" in p["rule"] for p in nan_path[:-1])


# --- the C export ------------------------------------------------------------------------------------------------
def _compile_object(c_file, tmp_path, flags):
    obj = tmp_path / (c_file.stem + ".o")
    proc = subprocess.run([c_compiler(), *flags, "-c", str(c_file), "-o", str(obj)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return obj


@pytest.mark.parametrize("level", ["-O0", "-O2", "-O3"])
def test_c_export_compiles_clean_with_every_warning(tmp_path, level):
    _compile_object(GENERATED / "c" / "treegen_controller.c", tmp_path, STRICT + EXTRA_WARNINGS + [level])
    minimal = next(p for p in export(GENERATED / "tree.json", "c", tmp_path / "minimal") if p.suffix == ".c")
    _compile_object(minimal, tmp_path, STRICT + EXTRA_WARNINGS + [level])


# --- comment levels: minimal (the default) and rules (generated/) -------------------------------------------------
@pytest.fixture(scope="module")
def minimal_exports(tmp_path_factory):
    out = tmp_path_factory.mktemp("minimal")
    return {fmt: next(p for p in export(GENERATED / "tree.json", fmt, out / fmt) if p.suffix == f".{fmt}")
            for fmt in ("py", "c")}


@pytest.mark.parametrize("fmt", ["py", "c"])
def test_minimal_comments_leave_the_code_and_drop_the_rules(minimal_exports, fmt):
    """Without its comments the minimal export is line for line the rules export, less C's <name>_rule."""
    minimal = minimal_exports[fmt].read_text()
    rules = (GENERATED / fmt / minimal_exports[fmt].name).read_text()
    mark = "#" if fmt == "py" else "/*"
    assert f"{mark} node 0:" in rules and f"{mark} node " not in minimal and f"{mark} leaf " not in minimal
    if fmt == "c":
        assert "treegen_controller_rule(" in rules and "_rule(" not in minimal
        rules = rules[:rules.index("const char *treegen_controller_rule")] + rules[rules.index("/* The self-test's"):]
    strip = (lambda line: line.split("  # node ")[0].split("  # leaf ")[0]) if fmt == "py" else \
        (lambda line: line.split(" /* node ")[0].split(" /* leaf ")[0])
    code = [strip(line) for line in rules.splitlines() if not line.startswith((" *", "/*", "#"))]
    assert code == [line for line in minimal.splitlines() if not line.startswith((" *", "/*", "#"))]


@pytest.mark.parametrize("fmt", ["py", "c"])
def test_minimal_exports_are_proved_equal_to_the_tree(minimal_exports, fmt):
    """Both functions of the default export, act and the path function, are translation-validated."""
    from treegen.verification.pathcheck import validate_path_function
    from treegen.verification.translation import validate_translation

    if fmt == "c":
        c_compiler()
    tree = tree_mod.load(GENERATED / "tree.json")
    assert validate_translation(tree, minimal_exports[fmt], fmt)["verdict"] == "proved"
    assert validate_path_function(tree, minimal_exports[fmt], fmt)["verdict"] == "proved"


def test_an_unknown_comments_level_is_refused_before_anything_is_written(tmp_path, capsys):
    with pytest.raises(TreegenError, match="comments"):
        export(SAMPLE_TREE, "c", tmp_path / "out", comments="verbose")
    assert not (tmp_path / "out").exists()
    assert cli_main(["export", str(SAMPLE_TREE), "--format", "c", "--out", str(tmp_path / "o"), "--comments", "rules"]) == 0
    assert "treegen_controller_rule(" in (tmp_path / "o" / "treegen_controller.h").read_text()


def test_c_export_calls_nothing_and_holds_no_state(tmp_path):
    """Calls only to functions the file defines, none of them calling itself or a caller (so no recursion, no
    libc), nothing undefined in the object, and no writable data (built as position-independent code, where
    pointer tables would land in .data.rel.ro)."""
    from pycparser import c_ast, c_parser

    c_file = GENERATED / "c" / "treegen_controller.c"
    pre = subprocess.run([c_compiler(), "-E", "-P", "-std=c99", "-D__asm__(x)=", f"-I{c_file.parent}", str(c_file)],
                         capture_output=True, text=True, check=True).stdout
    calls: dict[str, set] = {}

    class Calls(c_ast.NodeVisitor):
        def visit_FuncDef(self, node):
            self.current = node.decl.name
            calls[self.current] = set()
            self.generic_visit(node)

        def visit_FuncCall(self, node):
            calls[self.current].add(node.name.name)

    Calls().visit(c_parser.CParser().parse(pre))
    assert calls["treegen_controller_act"] <= {"rounded", "clip"}  # clip: the affine leaves' bounds
    assert calls["treegen_controller_self_test"] == {"treegen_controller_act"}
    assert all(callees <= set(calls) for callees in calls.values()), calls
    leaves = {f for f, callees in calls.items() if not callees}
    assert all(callees <= leaves | {"treegen_controller_act"} for callees in calls.values()), "a call chain deeper than 2"
    obj = _compile_object(c_file, tmp_path, STRICT + ["-O2", "-fPIC"])
    nm = subprocess.run(["nm", "--undefined-only", str(obj)], capture_output=True, text=True)
    sections = subprocess.run(["objdump", "-h", str(obj)], capture_output=True, text=True)
    if nm.returncode != 0 or sections.returncode != 0:
        pytest.skip("binutils (nm, objdump) are not available")
    assert nm.stdout.strip() == ""
    for line in sections.stdout.splitlines():
        parts = line.split()
        if len(parts) > 2 and parts[0].isdigit() and parts[1].startswith((".data", ".bss")):
            assert int(parts[2], 16) == 0, line


# --- any valid tree --------------------------------------------------------------------------------------------
def _odd_tree_dict(kind: str) -> dict:
    """A single-leaf tree, or one with a biased feature of negative, zero and unit coefficients on two inputs."""
    base = {"format": "treegen.tree", "version": 1,
            "semantics": {"feature": tree_mod.FEATURE_RULE, "split": tree_mod.SPLIT_RULE},
            "action": {"name": "u", "low": -1.0, "high": 1.0}, "provenance": {}}
    if kind == "leaf":
        return {**base, "inputs": ["a"], "features": [{"name": "a", "bias": 0.0, "terms": [{"input": "a", "coefficient": 1.0}]}],
                "nodes": [{"id": 0, "value": -0.25}]}
    features = [{"name": "mix", "bias": 0.5, "terms": [{"input": "p", "coefficient": -1.0},
                                                      {"input": "q", "coefficient": -2.5},
                                                      {"input": "p", "coefficient": 0.0}]},
                {"name": "q_scaled", "bias": 0.0, "terms": [{"input": "q", "coefficient": -0.75}]},
                {"name": "q", "bias": 0.0, "terms": [{"input": "p", "coefficient": 3.0}]}]
    nodes = [{"id": 0, "feature": 0, "threshold": 0.1, "left": 1, "right": 2, "missing": "right"},
             {"id": 1, "feature": 1, "threshold": -1e300, "left": 3, "right": 4, "missing": "left"},
             {"id": 2, "feature": 2, "threshold": 3.5e38, "left": 5, "right": 6, "missing": "left"},
             {"id": 3, "value": -1.0}, {"id": 4, "value": -0.0}, {"id": 5, "value": 0.5}, {"id": 6, "value": 1.0}]
    if kind == "affine_mixed":  # laws with a -0.0 bias, a bias beyond the bounds, 1e300 and 1e-300 coefficients
        nodes[4] = {"id": 4, "value": -0.0, "law": [{"feature": 2, "coefficient": 1.0}]}
        nodes[5] = {"id": 5, "value": 40.0, "law": [{"feature": 0, "coefficient": -2.5},
                                                    {"feature": 1, "coefficient": 1e300},
                                                    {"feature": 2, "coefficient": 1e-300},
                                                    {"feature": 0, "coefficient": 0.0}]}
        base = {**base, "version": 2, "semantics": {**base["semantics"], "leaf": tree_mod.LEAF_RULE}}
    return {**base, "inputs": ["p", "q", "unused"], "features": features, "nodes": nodes}


@pytest.mark.parametrize("kind", ["leaf", "mixed", "affine_mixed"])
def test_unusual_trees_export_and_agree(tmp_path, kind):
    tree_path = tmp_path / "tree.json"
    tree_mod.save(tree_mod.from_dict(_odd_tree_dict(kind)), tree_path)
    tree = tree_mod.load(tree_path)
    rng = np.random.default_rng(3)
    n = len(tree.inputs)
    groups = [random_states(rng, 3000, scale=(1.0,) * n), special_states(tree, rng, 50)]
    if kind != "leaf":
        groups.append(threshold_states(tree, rng))
    states = np.concatenate(groups)
    expected = tree.predict(states)
    module = load_python(export(tree_path, "py", tmp_path / "py")[0], f"odd_{kind}")
    assert same([module.act(s) for s in states.tolist()], expected).all()
    c_file = next(p for p in export(tree_path, "c", tmp_path / "c") if p.suffix == ".c")
    batch = CBatch(c_file, tree, tmp_path, STRICT + EXTRA_WARNINGS + ["-O2"], kind)
    assert same(batch.act(states), expected).all()
    assert (batch.leaves(states)[0] == tree.apply(states)).all()
    assert batch.self_test() == 0
    fmu_platform()
    fmu = export(tree_path, "fmu", tmp_path / "fmu")[0]
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmu)) == []


def test_a_threshold_beyond_float32_is_folded_not_printed_as_inf(tmp_path):
    """3.5e38 is beyond float32 (float32 of it is inf): the emitted test uses the finite float64 bound."""
    import re

    tree_path = tmp_path / "tree.json"
    tree_mod.save(tree_mod.from_dict(_odd_tree_dict("mixed")), tree_path)
    bound = number(tree_mod.float32_le_bound(3.5e38))
    py = export(tree_path, "py", tmp_path / "py")[0]
    constants = [n.value for n in ast.walk(ast.parse(py.read_text())) if isinstance(n, ast.Constant)]
    assert all(math.isfinite(v) for v in constants if isinstance(v, float))
    c_file = next(p for p in export(tree_path, "c", tmp_path / "c") if p.suffix == ".c")
    code = re.sub(r'/\*.*?\*/|"[^"\n]*"', "", c_file.read_text(), flags=re.S)  # comments and strings out
    assert not re.search(r"\b(inf|nan|INFINITY|NAN|HUGE_VAL)\b", code, flags=re.I)
    assert bound in py.read_text() and bound in code


# --- the command ---------------------------------------------------------------------------------------------------
def test_cli_export_prints_the_paths(tmp_path, capsys):
    assert cli_main(["export", str(SAMPLE_TREE), "--format", "py", "--out", str(tmp_path), "--name", "ctl"]) == 0
    assert capsys.readouterr().out.strip() == str(tmp_path / "ctl.py")
    assert load_python(tmp_path / "ctl.py", "cli_ctl").act([0, 0, 0, 0]) == \
        tree_mod.load(SAMPLE_TREE).predict([[0, 0, 0, 0]])[0]


def test_cli_export_errors_are_one_line(tmp_path, capsys):
    assert cli_main(["export", str(tmp_path / "missing.json"), "--format", "c", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("treegen: error:") and "no such tree file" in err and len(err.strip().splitlines()) == 1
    assert cli_main(["export", str(SAMPLE_TREE), "--format", "c", "--out", str(tmp_path / "o"), "--name", "a b"]) == 2
    assert "not a safe name" in capsys.readouterr().err


def test_an_export_name_renames_every_identifier(tmp_path):
    paths = export(SAMPLE_TREE, "c", tmp_path, name="pendulum_tree")
    assert sorted(p.name for p in paths) == ["pendulum_tree.c", "pendulum_tree.h"]
    header = (tmp_path / "pendulum_tree.h").read_text()
    assert "double pendulum_tree_act(const double obs[PENDULUM_TREE_N_INPUTS]);" in header
    assert "int pendulum_tree_path(" in header and "#ifndef PENDULUM_TREE_H" in header


def test_export_and_translation_never_import_sklearn_or_torch():
    run_without_heavy_imports(f"""
        import treegen.export, treegen.export.fmu, treegen.export.regenerate, treegen.verification.translation
        from treegen.export import render
        from treegen import tree
        render(tree.load({str(SAMPLE_TREE)!r}), 'py'); render(tree.load({str(SAMPLE_TREE)!r}), 'c')
    """)
