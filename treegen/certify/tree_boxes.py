"""A tree over boxes of observations: which leaves each box may reach, and each leaf's action interval over it.

Routing follows tree.py's rule exactly: left iff float32(v) <= threshold, i.e. v <= float32_le_bound(threshold) in
float64, v the feature's float64 value; the feature's interval is outward rounded, so it holds every float the tree
computes. A discrete plant's action is the leaf's output taken as a class index (the nearest integer, clipped to
the plant's actions), so a class leaf and a thresholded one-output tree read the same way.
"""

from __future__ import annotations

import numpy as np

from treegen.certify.interval import Interval
from treegen.tree import Tree, float32_le_bound


class BoxTree:
    """A loaded tree, read over intervals (Interval or Dual observation entries)."""

    def __init__(self, tree: Tree, discrete: int = 0):
        self.tree = tree
        self.discrete = discrete  # the number of discrete actions, 0 for a box action
        self.leaf_ids = [nd.id for nd in tree.nodes if nd.is_leaf]
        self.bounds = {nd.id: float32_le_bound(nd.threshold) for nd in tree.nodes if not nd.is_leaf}

    def feature(self, k: int, obs):
        f = self.tree.features[k]
        acc = None
        for i, c in f.terms:
            term = obs[i] if c == 1.0 else (-obs[i] if c == -1.0 else obs[i] * c)  # exact: no outward step
            acc = term if acc is None else acc + term
        for a, b, c in f.products:
            term = _product_term(obs[a], obs[b], c, a == b)
            acc = term if acc is None else acc + term
        if acc is None:
            return Interval(np.full(np.shape(_lo(obs[0])), f.bias))
        return acc + f.bias if f.bias else acc

    def route(self, obs, ranges: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(reach (n, leaves) bool, first_split (n,) int): the leaves each box may reach, and the first node where
        it may go both ways (-1: one leaf). ranges: feature index -> (lo, hi), tighter ranges known already."""
        n = len(np.atleast_1d(_lo(obs[0])))
        col = {leaf: j for j, leaf in enumerate(self.leaf_ids)}
        reach = np.zeros((n, len(self.leaf_ids)), dtype=bool)
        first = np.full(n, -1, dtype=np.int64)
        stack = [(0, np.ones(n, dtype=bool))]
        cache = dict(ranges or {})
        while stack:
            nid, mask = stack.pop()
            if not mask.any():
                continue
            nd = self.tree.nodes[nid]
            if nd.is_leaf:
                reach[mask, col[nid]] = True
                continue
            if nd.feature not in cache:
                v = self.feature(nd.feature, obs)
                v = v.v if hasattr(v, "d") else v
                cache[nd.feature] = (np.broadcast_to(v.lo, (n,)), np.broadcast_to(v.hi, (n,)))
            lo, hi = cache[nd.feature]
            b = self.bounds[nid]
            left, right = mask & (lo <= b), mask & (hi > b)
            both = left & right & (first < 0)
            first[both] = nid
            stack.append((nd.right, right))
            stack.append((nd.left, left))
        return reach, first

    def leaf_action(self, leaf: int, obs, known: dict | None = None):
        """The leaf's output over the boxes: its constant, or its clipped affine law (outward rounded). known:
        feature index -> its value over obs, computed already."""
        nd = self.tree.nodes[leaf]
        n = np.shape(_lo(obs[0]))
        if not nd.is_affine:
            return Interval(np.full(n, nd.value))
        acc = None
        for k, c in nd.law:
            term = (known[k] if known and k in known else self.feature(k, obs)) * c
            acc = term if acc is None else acc + term
        acc = acc + nd.value
        return _clip(acc, self.tree.action_low, self.tree.action_high)

    def as_index(self, u: Interval) -> Interval:
        """A discrete plant's action indices for leaf outputs u: nearest integer, clipped to 0..n-1."""
        top = self.discrete - 1
        return Interval(np.clip(np.rint(u.lo), 0, top), np.clip(np.rint(u.hi), 0, top))

    def float_action(self, obs: np.ndarray) -> np.ndarray:
        """The action the plant gets for float observation rows: the tree's output, or its class index."""
        u = self.tree.predict(obs)
        if self.discrete:
            return np.clip(np.rint(u), 0, self.discrete - 1).astype(np.int64)
        return u


def _product_term(xa, xb, c: float, square: bool):
    """(c * x_a) * x_b over intervals in the file's order, each product outward rounded, so it holds the float64
    value; a square keeps the sign of c (fl(fl(c x) x) has it), which the two products alone would lose."""
    first = xa if c == 1.0 else (-xa if c == -1.0 else xa * c)  # a +-1 coefficient is exact
    term = first * xb
    if square and isinstance(term, Interval):
        term = Interval(np.maximum(term.lo, 0.0), term.hi) if c > 0 else Interval(term.lo, np.minimum(term.hi, 0.0))
    return term


def _lo(v):
    if hasattr(v, "d"):
        return v.v.lo
    return v.lo if isinstance(v, Interval) else np.asarray(v)


def _clip(x, lo: float, hi: float):
    if hasattr(x, "clip_to"):  # a centred form (certify.centred.CF)
        return x.clip_to(lo, hi)
    if hasattr(x, "d"):
        from treegen.certify.arith import IntervalOps

        return IntervalOps.clip(x, lo, hi)
    return Interval(np.clip(x.lo, lo, hi), np.clip(x.hi, lo, hi))
