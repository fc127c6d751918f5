"""Read a fitted scikit-learn DecisionTreeRegressor into the tree file's form (the only reader of sklearn objects)."""

from __future__ import annotations

import math

import numpy as np

from treegen import plant
from treegen.tree import Feature, Node, Tree

_F32_MAX = float(np.finfo(np.float32).max)


def fold_threshold(t: float) -> float:
    """A finite threshold with the same routing for every input scikit-learn accepts (finite in float32).

    scikit-learn writes +inf when only NaN goes right; float32 max routes every finite float32 left too.
    -inf is folded exactly: below -float32 max only float32(-inf) compares <=.
    """
    if t == math.inf:
        return _F32_MAX
    if t == -math.inf:
        return math.nextafter(-_F32_MAX, -math.inf)
    return t


def tree_from_sklearn(model, features: list[Feature], provenance: dict | None = None,
                      inputs=plant.OBS_NAMES, action=(plant.ACTION_NAME, plant.ACTION_LOW, plant.ACTION_HIGH)) -> Tree:
    """Copy structure, float64 thresholds (infinite ones folded), leaf values and per-node NaN routing."""
    t = model.tree_
    if t.n_features != len(features):
        raise ValueError(f"the model splits on {t.n_features} features, {len(features)} were given")
    if t.n_outputs != 1:
        raise ValueError("only single-output trees are supported")
    missing_left = getattr(t, "missing_go_to_left", None)
    nodes = []
    for k in range(t.node_count):
        left, right = int(t.children_left[k]), int(t.children_right[k])
        samples = int(t.n_node_samples[k])
        if left == -1:
            nodes.append(Node(id=k, value=float(t.value[k, 0, 0]), samples=samples))
        else:
            nodes.append(Node(id=k, feature=int(t.feature[k]), threshold=fold_threshold(float(t.threshold[k])), left=left, right=right,
                              missing_left=bool(missing_left[k]) if missing_left is not None else False,
                              samples=samples))
    name, low, high = action
    return Tree(tuple(inputs), tuple(features), tuple(nodes), name, float(low), float(high), dict(provenance or {}))
