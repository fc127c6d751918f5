"""`treegen import`: a user's own scikit-learn trees (a 6-input regressor, a 3-class classifier) saved with skops,
imported, exported as Python, C, FMI 2.0 and FMI 3.0, agree with the model's own predict on 100k random states,
every threshold exactly and one float32 and one float64 step either side of it, and NaN rows; verify proves and
refutes properties on an imported tree; the report and explain work without the plant."""

from __future__ import annotations

import ctypes
import json
import pickle
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from test_export_support import CBatch, F32_MAX, STRICT, base_states, fmu_platform, load_python, same, threshold_states
from treegen import tree as tree_mod
from treegen.cli import main
from treegen.errors import TreegenError

ROOT = Path(__file__).resolve().parent.parent
N_RANDOM = 100_000
FORMATS = ("py", "c", "fmu", "fmu3")


def _fit(kind: str):
    """A fitted model on seeded synthetic data, NaN in its training data so both missing sides occur."""
    from sklearn.tree import DecisionTreeClassifier, DecisionTreeRegressor

    rng = np.random.default_rng(14)
    if kind == "regressor":
        X = rng.normal(size=(6000, 6))
        y = 2.0 * X[:, 0] - X[:, 1] + np.sin(3.0 * X[:, 2]) + 0.3 * X[:, 3] * X[:, 4] - 0.2 * X[:, 5]
        X[rng.random(X.shape) < 0.03] = np.nan
        return DecisionTreeRegressor(max_depth=8, random_state=0).fit(X, y)
    X = rng.normal(size=(6000, 3))
    labels = np.digitize(X[:, 0] + 0.5 * X[:, 1] - X[:, 2] ** 2, [-1.0, 0.3]) * 5 - 5  # classes -5, 0, 5
    X[rng.random(X.shape) < 0.03] = np.nan
    return DecisionTreeClassifier(max_depth=7, random_state=0).fit(X, labels)


@pytest.fixture(scope="module", params=["regressor", "classifier"])
def imported(request, tmp_path_factory):
    """The model saved with skops, imported by the CLI, and exported in every format once."""
    import skops.io as sio

    model = _fit(request.param)
    out = tmp_path_factory.mktemp(f"import-{request.param}")
    sio.dump(model, out / "model.skops")
    inputs = ["a", "b", "c", "d", "e", "f"][: model.n_features_in_]
    assert main(["import", str(out / "model.skops"), "--out", str(out / "tree.json"), "--inputs", ",".join(inputs),
                 "--output", "u"]) == 0
    tree = tree_mod.load(out / "tree.json")
    fmu_platform()
    from treegen.export import export

    paths = {fmt: export(out / "tree.json", fmt, out / fmt) for fmt in FORMATS}
    return {"kind": request.param, "model": model, "tree": tree, "dir": out, "paths": paths, "inputs": inputs}


@pytest.fixture(scope="module")
def cases(imported):
    tree = imported["tree"]
    rng = np.random.default_rng(15)
    n = len(tree.inputs)
    random = base_states(tree, rng, N_RANDOM)
    thresholds = threshold_states(tree, rng)
    nan_rows = base_states(tree, rng, 200 * n)
    for i in range(n):
        nan_rows[i * 200 : (i + 1) * 200, i] = np.nan
    nan_rows[:50] = np.where(rng.random((50, n)) < 0.5, np.nan, nan_rows[:50])
    groups = {"random": random, "thresholds": thresholds, "nan": nan_rows}
    states = np.concatenate(list(groups.values()))
    ok = in_sklearn_domain(states)
    states = states[ok]  # the few rows past float32's range are left out (see in_sklearn_domain)
    return {"groups": groups, "states": states, "expected": sklearn_predict(imported["model"], states),
            "left_out": int((~ok).sum())}


def in_sklearn_domain(states: np.ndarray) -> np.ndarray:
    """Rows whose finite entries stay finite in float32. scikit-learn casts to float32 with only a warning, and
    a NaN-only split (threshold +inf, which the tree file folds to float32 max) then sends an overflowed value
    left, the tree file right: a float64 at or past float32 max + half an ulp is outside what both agree on."""
    with np.errstate(over="ignore"):
        return ~np.any(np.isfinite(states) & ~np.isfinite(states.astype(np.float32)), axis=1)


def sklearn_predict(model, states: np.ndarray) -> np.ndarray:
    """model.predict as float64 on the rows in its domain (NaN elsewhere, and those rows are not compared)."""
    ok = in_sklearn_domain(states)
    out = np.full(len(states), np.nan)
    out[ok] = np.asarray(model.predict(states[ok]), dtype=np.float64)
    assert ok.mean() > 0.999
    return out


def _report(got, expected, states, label) -> str:
    bad = ~same(got, expected)
    return f"{label}: {int(bad.sum())} mismatches of {len(states)}; first {states[bad][:3].tolist()}"


def test_the_tree_file_names_its_inputs_and_how_classes_map(imported):
    tree = imported["tree"]
    assert tree.inputs == tuple(imported["inputs"]) and tree.action_name == "u"
    assert [f.name for f in tree.features] == imported["inputs"]
    assert {nd.missing_left for nd in tree.nodes if not nd.is_leaf} == {True, False}
    if imported["kind"] == "classifier":
        assert tree.provenance["classes"] == [-5, 0, 5] and tree.provenance["output"] == "the class label"
        assert {nd.value for nd in tree.leaves} == {-5.0, 0.0, 5.0}
        assert (tree.action_low, tree.action_high) == (-5.0, 5.0)
    else:
        values = [nd.value for nd in tree.leaves]
        assert (tree.action_low, tree.action_high) == (min(values), max(values))


def test_threshold_probes_sit_on_every_threshold(imported, cases):
    tree = imported["tree"]
    internal = [nd for nd in tree.nodes if not nd.is_leaf]
    assert len(cases["groups"]["thresholds"]) >= 7 * 3 * len(internal)
    for nd in internal[:20]:
        assert (cases["groups"]["thresholds"][:, nd.feature] == nd.threshold).any()


def test_the_tree_module_agrees_with_predict(imported, cases):
    got = imported["tree"].predict(cases["states"])
    assert not (~same(got, cases["expected"])).any(), _report(got, cases["expected"], cases["states"], "tree")


def test_python_export_agrees(imported, cases):
    act = load_python(imported["paths"]["py"][0], f"imported_{imported['kind']}").act
    got = np.array([act(s) for s in cases["states"].tolist()])
    assert not (~same(got, cases["expected"])).any(), _report(got, cases["expected"], cases["states"], "py")


def test_c_export_agrees(imported, cases, tmp_path):
    c_file = next(p for p in imported["paths"]["c"] if p.suffix == ".c")
    got = CBatch(c_file, imported["tree"], tmp_path, [*STRICT, "-O2"], "import").act(cases["states"])
    assert not (~same(got, cases["expected"])).any(), _report(got, cases["expected"], cases["states"], "c")


class BinaryFmu:
    """An FMU's binary called the way an FMI master does: instantiate and initialise through fmpy, then set the
    inputs, get the output and step for every state (no delay between set and get)."""

    def __init__(self, fmu_path: Path, unzip: Path, n_inputs: int):
        from fmpy import extract, read_model_description

        md = read_model_description(str(fmu_path))
        self.version = md.fmiVersion
        extract(str(fmu_path), str(unzip))
        if self.version == "2.0":
            from fmpy.fmi2 import FMU2Slave

            self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unzip), modelIdentifier=md.coSimulation.modelIdentifier,
                                 instanceName="import-test")
            self.fmu.instantiate()
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        else:
            from fmpy.fmi3 import FMU3Slave

            self.fmu = FMU3Slave(guid=md.guid, unzipDirectory=str(unzip), modelIdentifier=md.coSimulation.modelIdentifier,
                                 instanceName="import-test")
            self.fmu.instantiate()
            self.fmu.enterInitializationMode(startTime=0.0)
        self.fmu.exitInitializationMode()
        self.n = n_inputs

    def act(self, states: np.ndarray) -> np.ndarray:
        fmu, n = self.fmu, self.n
        vr_in, vr_out = (ctypes.c_uint * n)(*range(1, n + 1)), (ctypes.c_uint * 1)(0)
        values, out = (ctypes.c_double * n)(), (ctypes.c_double * 1)()
        got = np.empty(len(states))
        for k, s in enumerate(states.tolist()):
            values[:] = s
            if self.version == "2.0":
                fmu.fmi2SetReal(fmu.component, vr_in, n, values)
                fmu.fmi2GetReal(fmu.component, vr_out, 1, out)
                fmu.fmi2DoStep(fmu.component, 0.04 * k, 0.04, 1)
            else:
                fmu.fmi3SetFloat64(fmu.component, vr_in, n, values, n)
                fmu.fmi3GetFloat64(fmu.component, vr_out, 1, out, 1)
                fmu.doStep(0.04 * k, 0.04)
            got[k] = out[0]
        return got

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


@pytest.mark.parametrize("fmt", ["fmu", "fmu3"])
def test_fmus_agree(imported, cases, fmt, tmp_path):
    fmu = BinaryFmu(imported["paths"][fmt][0], tmp_path / "unzipped", len(imported["tree"].inputs))
    try:
        got = fmu.act(cases["states"])
    finally:
        fmu.close()
    assert not (~same(got, cases["expected"])).any(), _report(got, cases["expected"], cases["states"], fmt)


def test_fmus_validate_and_carry_no_plant_units(imported):
    from fmpy.validation import validate_fmu

    for fmt in ("fmu", "fmu3"):
        path = imported["paths"][fmt][0]
        assert validate_fmu(str(path)) == []
        md = zipfile.ZipFile(path).read("modelDescription.xml").decode()
        assert 'unit="m"' not in md and "DefaultExperiment" not in md  # nothing says what an imported tree's are


def test_explain_follows_the_imported_tree(imported, capsys):
    tree = imported["tree"]
    state = [0.1] * len(tree.inputs)
    assert main(["explain", str(imported["dir"] / "tree.json"), ",".join(map(str, state))]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert out[-1].startswith(f"THEN u = {float(tree.predict([state])[0])!r}")
    assert len(out) == len(tree.decision_path(state))


def test_report_works_without_the_plant(imported, tmp_path, capsys):
    out = tmp_path / "report"
    assert main(["report", str(imported["dir"] / "tree.json"), "--out", str(out)]) == 0
    said = capsys.readouterr()
    assert said.err.count("need the plant") == 1 and said.out.strip().endswith("index.html")
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == [
        "index.html", "report.json", "rules.txt", "tree_diagram.png", "tree_diagram.svg"]
    index = (out / "index.html").read_text()
    assert "need the plant" in index and "dashboard.html" not in index
    assert "THEN u = " in (out / "rules.txt").read_text()


def test_evaluate_and_cosim_say_they_need_the_plant(imported, capsys):
    tree = str(imported["dir"] / "tree.json")
    assert main(["evaluate", tree, "--episodes", "1"]) == 2
    assert main(["cosim", str(imported["paths"]["fmu"][0]), "--tree", tree, "--episodes", "1", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("treegen: error: ") for line in err)


# --- verify on an imported tree ----------------------------------------------------------------------------
SPEC = """
seed = 0
[[property]]
name = "u-in-bounds"
kind = "output_bounds"
nonfinite = true
[[property]]
name = "u-nonnegative"
kind = "sign"
claim = "u >= 0"
box = { a = [-3.0, -2.0], b = [-0.5, 0.5], c = [-0.5, 0.5] }
"""


def test_verify_proves_bounds_and_refutes_a_false_sign_with_a_replayed_counterexample(imported, tmp_path, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    report = tmp_path / "verify.json"
    rc = main(["verify", str(imported["dir"] / "tree.json"), "--spec", str(spec), "--report", str(report)])
    capsys.readouterr()
    assert rc == 1  # the false claim is expected to hold by the spec, so verify fails, as it must
    props = {p["name"]: p for p in json.loads(report.read_text())["properties"]}
    assert props["u-in-bounds"]["verdict"] == "proved"
    refuted = props["u-nonnegative"]
    assert refuted["verdict"] == "refuted"
    assert refuted["replay"]["tree"]["reproduces"]
    state = [float.fromhex(h) for h in refuted["counterexample"]["state_hex"]]
    assert imported["tree"].predict([state])[0] < 0
    assert float(imported["model"].predict(np.array([state]))[0]) < 0  # the model itself breaks the claim there


# --- refusals: one line each, before any work -------------------------------------------------------------
def _error(args, capsys) -> str:
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("treegen: error: ") and err.count("\n") == 1 and "Traceback" not in err
    return err


def test_a_pickle_is_refused_without_being_unpickled(tmp_path, capsys):
    marker = tmp_path / "unpickled"

    class Boom:
        def __reduce__(self):
            return (Path.touch, (marker,))

    bad = tmp_path / "model.pkl"
    bad.write_bytes(pickle.dumps(Boom()))
    assert "a pickle file; treegen never unpickles" in _error(["import", str(bad), "--out", str(tmp_path / "t.json")],
                                                              capsys)
    assert not marker.exists() and not (tmp_path / "t.json").exists()
    renamed = tmp_path / "model.skops"
    renamed.write_bytes(bad.read_bytes())
    assert "pickle" in _error(["import", str(renamed), "--out", str(tmp_path / "t.json")], capsys)


def test_other_model_types_and_untrusted_types_are_refused(tmp_path, capsys):
    import skops.io as sio
    from sklearn.linear_model import LinearRegression

    X = np.random.default_rng(0).normal(size=(50, 2))
    sio.dump(LinearRegression().fit(X, X[:, 0]), tmp_path / "linear.skops")
    assert "treegen imports a fitted DecisionTreeRegressor or DecisionTreeClassifier" in _error(
        ["import", str(tmp_path / "linear.skops"), "--out", str(tmp_path / "t.json")], capsys)
    (tmp_path / "not.skops").write_text("hello")
    assert "not a skops file" in _error(["import", str(tmp_path / "not.skops"), "--out", str(tmp_path / "t.json")],
                                        capsys)
    assert "no such file" in _error(["import", str(tmp_path / "none.skops"), "--out", str(tmp_path / "t.json")], capsys)


@pytest.mark.parametrize("extra, message", [
    (["--inputs", "a,b"], "has 6 inputs, 2 names were given"),
    (["--inputs", "a,b,c,d,e,a"], "must be distinct"),
    (["--inputs", "a,b,c,d,e,f\nTHEN"], "not a safe name"),
    (["--inputs", "a,b,c,d,e,return"], "reserved"),
    (["--output", "a", "--inputs", "a,b,c,d,e,f"], "also an input name"),
    (["--output", "obs"], "reserved"),
    (["--low", "0"], "both --low and --high"),
    (["--low", "0", "--high", "1"], "leave out leaf values"),
    (["--low", "1", "--high", "0"], "low < high"),
])
def test_bad_names_and_bounds_are_refused(tmp_path, capsys, extra, message):
    import skops.io as sio

    sio.dump(_fit("regressor"), tmp_path / "model.skops")
    out = tmp_path / "t.json"
    assert message in _error(["import", str(tmp_path / "model.skops"), "--out", str(out), *extra], capsys)
    assert not out.exists()


def test_out_never_replaces_a_users_file(tmp_path, capsys):
    import skops.io as sio

    sio.dump(_fit("classifier"), tmp_path / "model.skops")
    mine = tmp_path / "notes.json"
    mine.write_text('{"my": "notes"}')
    assert "not a JSON file treegen wrote" in _error(["import", str(tmp_path / "model.skops"), "--out", str(mine)],
                                                     capsys)
    assert mine.read_text() == '{"my": "notes"}'
    assert "not a regular file" in _error(["import", str(tmp_path / "model.skops"), "--out", str(tmp_path)], capsys)
    tree = tmp_path / "tree.json"
    assert main(["import", str(tmp_path / "model.skops"), "--out", str(tree)]) == 0
    first = tree.read_bytes()
    assert main(["import", str(tmp_path / "model.skops"), "--out", str(tree)]) == 0  # its own file: replaced
    assert tree.read_bytes() == first  # deterministic: byte-identical
    capsys.readouterr()


def test_python_api_from_sklearn_and_string_labels():
    from sklearn.tree import DecisionTreeClassifier

    from treegen.sklearn_reader import from_sklearn

    X = np.random.default_rng(1).normal(size=(300, 2))
    labels = np.where(X[:, 0] > 0.2, "go", np.where(X[:, 1] > 0, "stay", "back"))
    model = DecisionTreeClassifier(max_depth=3, random_state=0).fit(X, labels)
    tree = from_sklearn(model, inputs=["p", "q"], output="choice", bounds=(0.0, 2.0))
    assert tree.provenance["classes"] == ["back", "go", "stay"]
    assert tree.provenance["output"] == "the class's position in classes"
    states = np.random.default_rng(2).normal(size=(2000, 2))
    assert np.array_equal(model.classes_[tree.predict(states).astype(int)], model.predict(states))
    with pytest.raises(TreegenError, match="needs|is not fitted"):
        from_sklearn(DecisionTreeClassifier())


@pytest.mark.slow
def test_the_readme_example_runs(tmp_path):
    """The README's "Import your own tree" commands, in a fresh folder."""
    import os

    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    env_py = [sys.executable, "-m", "treegen.cli"]
    run = lambda *cmd: subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, env=env)  # noqa: E731
    assert run(sys.executable, str(ROOT / "examples" / "import_sklearn" / "fit_example.py"), "model.skops").returncode == 0
    assert run(*env_py, "import", "model.skops", "--out", "tree.json", "--inputs", "a,b,c,d,e,f",
               "--output", "y").returncode == 0
    exported = run(*env_py, "export", "tree.json", "--format", "fmu3", "--out", "out")
    assert exported.returncode == 0, exported.stderr
    verified = run(*env_py, "verify", "tree.json", "--spec", str(ROOT / "examples" / "import_sklearn" / "spec.toml"))
    assert verified.returncode == 0, verified.stdout + verified.stderr
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("## Import your own tree"):]
    for line in ("treegen import model.skops --out tree.json --inputs a,b,c,d,e,f --output y",
                 "treegen export tree.json --format fmu3 --out out",
                 "treegen verify tree.json --spec examples/import_sklearn/spec.toml"):
        assert line in section
