"""Closed-loop certificates: invariant sets and reachability of a tree on MuJoCo's linearised pendulum, with the
linearisation error W proved on the equations of motion (or sampled), and CMA-ES falsification against MuJoCo itself
(docs/VERIFICATION.md)."""

from treegen.certify.run import CertifyConfig, run_certify

__all__ = ["CertifyConfig", "run_certify"]
