"""treegen: distil a deep-RL policy into a small, verifiable decision-tree controller."""

__version__ = "0.1.0"


def from_sklearn(model, inputs=None, output: str = "y", bounds=None):
    """A fitted scikit-learn DecisionTreeRegressor/Classifier as a treegen Tree (see treegen.sklearn_reader)."""
    from treegen.sklearn_reader import from_sklearn as read

    return read(model, inputs=inputs, output=output, bounds=bounds)
