"""Closed-loop certificates: invariant sets and bounded-horizon reachability of a tree on MuJoCo's linearised
pendulum, with a sampled disturbance set, and CMA-ES falsification against MuJoCo itself (docs/VERIFICATION.md)."""

from treegen.certify.run import CertifyConfig, run_certify

__all__ = ["CertifyConfig", "run_certify"]
