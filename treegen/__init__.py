"""treegen: distil a deep-RL policy into a small, verifiable decision-tree controller."""

__version__ = "0.1.0"

