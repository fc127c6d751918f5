"""Verification: a tree file's properties (verify/*.toml) proved or refuted with Z3, counterexamples replayed.

Never imports scikit-learn or torch: the teacher, when a spec is checked against it, arrives as a callable.
"""

from treegen.verification.run import verify

__all__ = ["verify"]
