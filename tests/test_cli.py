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
