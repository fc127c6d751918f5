"""Checking a spec against the teacher by sampling: a property the teacher itself violates is a bad spec.

The teacher arrives as a plain callable act(states (n, d)) -> actions (n,) so this package never imports torch;
the CLI loads treegen.teacher and passes Teacher(...).act in.
"""

from __future__ import annotations

import numpy as np

from treegen.tree import Tree, feature_values
from treegen.verification import spec as spec_mod

UNBOUNDED_SAMPLE = 10.0  # an input the box leaves unbounded is sampled in [-10, 10]: the plant never goes farther


def sample_box(tree: Tree, box, n: int, seed: int) -> np.ndarray:
    """n states drawn uniformly from the box (finite values only), deterministic in seed."""
    rng = np.random.default_rng(seed)
    lo = np.array([box.bounds.get(name, (-UNBOUNDED_SAMPLE, 0.0))[0] for name in tree.inputs])
    hi = np.array([box.bounds.get(name, (0.0, UNBOUNDED_SAMPLE))[1] for name in tree.inputs])
    return lo + (hi - lo) * rng.random((n, len(tree.inputs)))


def _claim_holds(claim: spec_mod.Claim, actions: np.ndarray) -> np.ndarray:
    a, v = actions, claim.value
    return {">": a > v, ">=": a >= v, "<": a < v, "<=": a <= v}[claim.op]


def violations(prop: spec_mod.Property, tree: Tree, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """Which sampled (state, action) pairs violate the property, for any policy's actions (NaN actions violate)."""
    if prop.kind == "output_bounds":
        low = tree.action_low if prop.low is None else prop.low
        high = tree.action_high if prop.high is None else prop.high
        return ~((actions >= low) & (actions <= high))
    if prop.kind == "sign":
        return ~_claim_holds(prop.claim, actions)
    if prop.kind == "threshold":
        bad = ~_claim_holds(prop.claim, actions)
        if prop.at_most is None:
            return np.zeros(len(states), dtype=bool)
        f = feature_values([spec_mod.threshold_feature(prop, tree)], states)[:, 0]
        return bad & ((f > prop.at_most) if prop.direction == "above" else (f < prop.at_most))
    if prop.law is not None:  # float64 is plenty here: the teacher's actions are float32 to begin with
        z = np.full(len(states), prop.law.bias)
        for name, c in prop.law.coefficients:
            z = z + c * states[:, tree.inputs.index(name)]
        if prop.law.clip:
            z = np.clip(z, tree.action_low, tree.action_high)
        return ~(np.abs(actions - z) <= prop.tolerance)
    raise ValueError("not applicable")


def check_policy(prop: spec_mod.Property, tree: Tree, act, seed: int, source: str) -> dict:
    """Sample the property's box, act, and count violations; thresholds also report the policy's empirical c."""
    if prop.kind == "equivalence" and prop.other is not None:
        return {"verdict": "not applicable", "note": "an equivalence of two tree files says nothing about the teacher"}
    n = prop.teacher_samples
    if n == 0:
        return {"verdict": "skipped", "note": "teacher_samples = 0"}
    states = sample_box(tree, prop.box, n, seed)
    actions = np.asarray(act(states), dtype=np.float64).reshape(-1)
    bad = violations(prop, tree, states, actions)
    out = {"source": source, "samples": n, "seed": seed, "violations": int(bad.sum())}
    if prop.box.nonfinite:
        out["note"] = "finite states only: a network propagates NaN, the claim about NaN and inf is the tree's"
    if prop.kind == "threshold":
        f = feature_values([spec_mod.threshold_feature(prop, tree)], states)[:, 0]
        wrong = ~_claim_holds(prop.claim, actions)
        if wrong.any():
            c = float(f[wrong].max() if prop.direction == "above" else f[wrong].min())
            out["empirical_threshold"] = c
        else:
            out["empirical_threshold"] = None
    holds = not bad.any()
    if prop.expect == "holds":
        out["verdict"] = "consistent" if holds else "violated: bad spec (the teacher itself breaks it)"
    else:
        out["verdict"] = "teacher also violates it" if not holds else "teacher satisfies it (a weakness of the tree)"
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        out["example"] = {"state": [float(v) for v in states[k]], "action": float(actions[k])}
    return out


def bad_spec(result: dict) -> bool:
    return str(result.get("verdict", "")).startswith("violated")
