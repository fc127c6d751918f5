"""CLI: user mistakes exit non-zero with one line, no traceback."""

import json
import subprocess
import sys

import pytest

from treegen.cli import main

TREE = "tests/data/sample_tree.json"


def _run(capsys, *argv):
    code = main(list(argv))
    err = capsys.readouterr().err.strip()
    return code, err


@pytest.mark.parametrize("argv,needle", [
    (["explain", "absent.json", "0,0,0,0"], "absent.json: no such tree file"),
    (["explain", TREE, "0,0,0"], "expected 4 values"),
    (["explain", TREE, "0,a,0,0"], "comma-separated numbers"),
    (["evaluate", "absent.json"], "no such tree file"),
    (["distill", "--out", "/tmp/treegen-never", "--max-depth", "0"], "--max-depth=0"),
])
def test_errors_are_one_line(capsys, argv, needle):
    code, err = _run(capsys, *argv)
    assert code == 2
    assert needle in err and len(err.splitlines()) == 1 and err.startswith("treegen: error:")


def test_malformed_tree_file(tmp_path, capsys):
    p = tmp_path / "t.json"
    p.write_text(json.dumps({"format": "treegen.tree", "version": 1}))
    code, err = _run(capsys, "explain", str(p), "0,0,0,0")
    assert code == 2 and "field 'semantics': missing" in err


def test_explain_prints_rules(capsys):
    assert main(["explain", TREE, "0,0.05,0,0"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("IF ") and out[-1].startswith("THEN force = ")


def _one_law_tree(tmp_path):
    """A one-leaf affine tree: force = clip(0.5 + 2.0 * x - 10.0 * theta, -3, 3)."""
    from treegen import tree as tree_mod

    base = tree_mod.load(TREE)
    leaf = tree_mod.Node(id=0, value=0.5, law=((0, 2.0), (1, -10.0)))
    path = tmp_path / "affine.json"
    tree_mod.save(tree_mod.Tree(base.inputs, base.features, (leaf,)), path)
    return path


@pytest.mark.parametrize("state,contributions,last", [
    ("0.25,0.01,0,0", ["0.5", "-0.1"], "within the bounds: the law itself"),
    ("2,0,0,0", ["4.0", "-0.0"], "above the bounds: clipped to 3.0"),
    ("0,nan,0,0", ["0.0", "nan"], "NaN: the leaf's bias clipped to the bounds, 0.5"),
])
def test_explain_prints_the_law_and_each_contribution(capsys, tmp_path, state, contributions, last):
    assert main(["explain", str(_one_law_tree(tmp_path)), state]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("THEN force = clip(0.5 + 2.0 * x - 10.0 * theta, -3.0, 3.0) = ")
    rows = {line.split()[0]: line.split() for line in out[2:-1]}
    assert [rows["x"][-1], rows["theta"][-1]] == contributions
    assert rows["bias"][-1] == "0.5" and out[-1].strip() == last


def test_console_script_exit_code():
    r = subprocess.run([sys.executable, "-m", "treegen.cli", "explain", "nope.json", "0,0,0,0"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("argv", [["evaluate", TREE, "--episodes", "0"], ["export"], ["nonsense"]])
def test_usage_mistakes_are_one_line(argv):
    r = subprocess.run([sys.executable, "-m", "treegen.cli", *argv], capture_output=True, text=True)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "error:" in r.stderr


def test_evaluate_refuses_a_tree_of_other_inputs(tmp_path, capsys):
    d = json.loads(open(TREE).read())
    d["inputs"][3] = "omega"
    for f in d["features"]:
        for t in f["terms"]:
            t["input"] = "omega" if t["input"] == "theta_dot" else t["input"]
    p = tmp_path / "t.json"
    p.write_text(json.dumps(d))
    code, err = _run(capsys, "evaluate", str(p), "--episodes", "1")
    assert code == 2 and "field 'inputs'" in err


def test_suggest_kd(capsys):
    assert main(["teacher", "suggest-kd"]) == 0
    kd = float(capsys.readouterr().out.splitlines()[-1].split("=")[-1].split()[0])
    assert 0.05 < kd < 0.5
