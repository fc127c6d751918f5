"""The tree module against scikit-learn: random, boundary and NaN inputs; the file format's validation."""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import threshold_and_value
from sklearn.tree import DecisionTreeRegressor

from treegen import features, tree
from treegen.sklearn_reader import tree_from_sklearn

DATA = "tests/data/sample_tree.json"


def _fit(with_nan: bool, seed: int = 0):
    rng = np.random.default_rng(seed)
    s = rng.normal(size=(4000, 4)) * [0.5, 0.1, 0.5, 0.8]
    y = np.clip(0.5 * s[:, 0] + 30 * s[:, 1] + 1.0 * s[:, 2] + 4 * s[:, 3], -3, 3)
    feats = features.build("pole_urgency", kd=0.15)
    x = tree.feature_values(feats, s)
    if with_nan:  # scikit-learn learns a per-node NaN direction only from NaN in training data
        x[rng.random(x.shape) < 0.05] = np.nan
    model = DecisionTreeRegressor(max_depth=7, random_state=0).fit(x, y)
    return model, tree_from_sklearn(model, feats), feats


def _boundary_states(t: tree.Tree) -> np.ndarray:
    """For every node: the input exactly at its threshold, one float32 and one float64 step either side."""
    rows = []
    np.seterr(over="ignore")
    for nd in t.nodes:
        if nd.is_leaf:
            continue
        f = t.features[nd.feature]
        thr = nd.threshold
        t32 = float(np.float32(thr))
        cands = {thr, math.nextafter(thr, math.inf), math.nextafter(thr, -math.inf), t32,
                 float(np.nextafter(np.float32(t32), np.float32(np.inf))),
                 float(np.nextafter(np.float32(t32), np.float32(-np.inf))),
                 tree.float32_le_bound(thr), math.nextafter(tree.float32_le_bound(thr), math.inf)}
        target = f.terms[0][0]  # theta_dot = 0 makes pole_urgency equal theta exactly
        for v in cands:
            s = np.zeros(len(t.inputs))
            s[target] = v
            rows.append(s)
    return np.array(rows)


@pytest.mark.parametrize("with_nan", [False, True])
def test_predict_equals_sklearn(with_nan):
    model, t, feats = _fit(with_nan)
    rng = np.random.default_rng(1)
    states = np.concatenate([rng.normal(size=(100_000, 4)) * [0.5, 0.1, 0.5, 0.8], _boundary_states(t)])
    nan_rows = np.repeat(states[:200], 4, axis=0)
    for j in range(4):
        nan_rows[j::4, j] = np.nan
    states = np.concatenate([states, nan_rows])
    x = tree.feature_values(feats, states)
    accepted = np.all(np.isnan(x) | (np.abs(x) <= np.finfo(np.float32).max), axis=1)  # sklearn rejects the rest
    assert accepted.mean() > 0.99
    states = states[accepted]
    expected = model.predict(x[accepted])
    assert np.array_equal(t.predict(states), expected)
    # decision_path ends in the same leaf as apply, and agrees with predict
    for s in states[::5000]:
        path = t.decision_path(s)
        assert path[-1]["value"] == t.predict(s)[0]
        assert path[-1]["node"] == t.apply(s)[0]


def test_nan_routing_is_per_node():
    _, t, _ = _fit(with_nan=True)
    assert {nd.missing_left for nd in t.nodes if not nd.is_leaf} == {True, False}


def test_infinite_sklearn_thresholds_are_folded():
    model, t, _ = _fit(with_nan=True)
    raw = model.tree_.threshold[model.tree_.children_left >= 0]
    assert np.isinf(raw).any(), "the fixture should exercise scikit-learn's NaN-only split"
    assert all(math.isfinite(nd.threshold) for nd in t.nodes)
    tree.loads(t.to_bytes())  # and the result is a valid file


def test_boundary_states_really_straddle_thresholds():
    """Guards the boundary test itself: the states must land on both sides of a threshold."""
    _, t, _ = _fit(False)
    nd = next(n for n in t.nodes if not n.is_leaf)
    y = tree.float32_le_bound(nd.threshold)
    assert np.float32(y) <= nd.threshold < float(np.float32(math.nextafter(y, math.inf)))


@settings(max_examples=3000, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False, width=64))
def test_float32_le_bound_is_exact(t):
    y = tree.float32_le_bound(t)
    with np.errstate(over="ignore"):
        assert float(np.float32(y)) <= t
        assert not float(np.float32(math.nextafter(y, math.inf))) <= t


@settings(max_examples=2000, deadline=None)
@given(threshold_and_value())
def test_float32_le_bound_rewrite(tv):
    t, v = tv  # v at, a few ulps around, or at a float32 rounding boundary of t (strategies.py)
    with np.errstate(over="ignore"):
        assert (float(np.float32(v)) <= t) == (v <= tree.float32_le_bound(t))


def test_inf_inputs_answer():
    t = tree.load(DATA)
    s = np.array([[np.inf, 0, 0, 0], [-np.inf, 0, 0, 0], [0, np.inf, 0, -np.inf], [0, 1e300, 0, 0]])
    out = t.predict(s)
    assert np.all(np.isfinite(out)) and np.all((out >= -3) & (out <= 3))


def test_save_load_round_trip_is_byte_identical(tmp_path):
    t = tree.load(DATA)
    tree.save(t, tmp_path / "a.json")
    t2 = tree.load(tmp_path / "a.json")
    assert t2.to_bytes() == t.to_bytes() == (tmp_path / "a.json").read_bytes()
    assert t2.sha256 == t.sha256


def _doc():
    return json.loads(open(DATA).read())


def _mutations():
    def m(fn):
        d = _doc()
        fn(d)
        return d

    first_internal = 0
    return [
        ("missing field", m(lambda d: d.pop("nodes")), "field 'nodes': missing"),
        ("wrong version", m(lambda d: d.update(version=2)), "field 'version'"),
        ("wrong type", m(lambda d: d["nodes"][first_internal].update(threshold="0.1")), "nodes[0].threshold"),
        ("bool as int", m(lambda d: d["nodes"][first_internal].update(left=True)), "nodes[0].left"),
        ("cycle", m(lambda d: d["nodes"][first_internal].update(right=0)), "reached twice"),
        ("dangling child", m(lambda d: d["nodes"][first_internal].update(left=10**6)), "does not exist"),
        ("feature out of range", m(lambda d: d["nodes"][first_internal].update(feature=99)), "out of range"),
        ("negative feature", m(lambda d: d["nodes"][first_internal].update(feature=-1)), "out of range"),
        ("leaf out of bounds", m(lambda d: next(n for n in d["nodes"] if "value" in n).update(value=7.5)),
         "outside the action bounds"),
        ("unknown input", m(lambda d: d["features"][4]["terms"][0].update(input="phi")), "not one of the inputs"),
        ("bad missing", m(lambda d: d["nodes"][first_internal].update(missing="up")), "nodes[0].missing"),
        ("id mismatch", m(lambda d: d["nodes"][3].update(id=4)), "nodes[3].id"),
        ("top not object", [], "top level"),
        ("wrong semantics", m(lambda d: d["semantics"].update(split="x < t")), "semantics.split"),
    ]


@pytest.mark.parametrize("name,doc,message", _mutations(), ids=[m[0] for m in _mutations()])
def test_malformed_files_name_the_field(tmp_path, name, doc, message):
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(tree.TreeFileError) as e:
        tree.load(p)
    assert message in str(e.value) and str(p) in str(e.value)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("text,message", [
    ('{"a": 1, "a": 2}', "duplicate key"),
    ('{"threshold": NaN}', "non-finite"),
    ('{"x": Infinity}', "non-finite"),
    ("{nope", "not JSON"),
    ("[" * 100_000, "nested too deeply"),
])
def test_hostile_json(tmp_path, text, message):
    p = tmp_path / "bad.json"
    p.write_text(text)
    with pytest.raises(tree.TreeFileError, match=message):
        tree.load(p)


def test_overflowing_threshold_is_refused(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text(open(DATA).read().replace('"threshold": ', '"threshold": 1e999, "was": ', 1))  # 1e999 parses as inf
    with pytest.raises(tree.TreeFileError):
        tree.load(p)


def test_unreachable_node(tmp_path):
    d = _doc()
    n = len(d["nodes"])
    d["nodes"].append({"id": n, "value": 0.0})
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    with pytest.raises(tree.TreeFileError, match="not reachable"):
        tree.load(p)


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(tree.TreeFileError, match="no such tree file"):
        tree.load(tmp_path / "absent.json")
    with pytest.raises(tree.TreeFileError, match="is a directory"):
        tree.load(tmp_path)


def test_wrong_state_shape():
    t = tree.load(DATA)
    with pytest.raises(ValueError, match="4 entries"):
        t.predict(np.zeros((2, 3)))
