"""Fit a small scikit-learn tree on synthetic data and save it with skops: the model `treegen import` reads.

    python examples/import_sklearn/fit_example.py model.skops

Six inputs a..f, y = 2a - b + sin(3c) (d, e, f are noise the tree may still split on), depth 6, seeded.
"""

import sys

import numpy as np
import skops.io as sio
from sklearn.tree import DecisionTreeRegressor


def main(out: str) -> None:
    rng = np.random.default_rng(0)
    X = rng.normal(size=(5000, 6))
    y = 2.0 * X[:, 0] - X[:, 1] + np.sin(3.0 * X[:, 2])
    model = DecisionTreeRegressor(max_depth=6, random_state=0).fit(X, y)
    sio.dump(model, out)
    print(f"{out}: DecisionTreeRegressor, {model.get_n_leaves()} leaves, depth {model.get_depth()}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "model.skops")
