"""Invariant ellipsoids of a tree on an analytic plant, proved by a paving in outward-rounded interval arithmetic.

E = {x : (x - c)' P (x - c) <= r}, P the Riccati solution of the plant's linearisation at c. E is invariant when
every cell of a paving of E (cells that surely miss E dropped) has every successor box, split by leaf, inside E:
a box is inside E when the quadratic's maximum over it (at a vertex: it is convex) is at most r. Cells that fail
are bisected down to `max_depth`. The largest r of a log grid (from the largest E inside the limits down to the
smallest holding the `contains` box) that is proved is the answer; a one-step float counterexample refutes an r.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from treegen.certify.interval import TWO_PI, Interval
from treegen.certify.plant_reach import Closed, Work, _cut, _split

MARGIN = 1e-9  # relative, on every comparison with r: far above the float error of a quadratic form


@dataclass
class Ellipsoid:
    center: np.ndarray
    P: np.ndarray
    r: float

    def half_widths(self) -> np.ndarray:
        return np.sqrt(self.r * np.diag(np.linalg.inv(self.P)))

    def gauge(self, X) -> np.ndarray:
        D = np.atleast_2d(X) - self.center
        return np.einsum("ij,jk,ik->i", D, self.P, D) / self.r

    def max_over(self, lo, hi) -> np.ndarray:
        """max of (x - c)' P (x - c) over each box: at one of its vertices (convex), each term rounded outward."""
        d = lo.shape[1]
        best = np.full(len(lo), -np.inf)
        for corner in itertools.product((0, 1), repeat=d):
            V = np.where(np.array(corner, dtype=bool), hi, lo) - self.center
            best = np.maximum(best, np.einsum("ij,jk,ik->i", V, self.P, V))
        return best * (1 + MARGIN) + 1e-300

    def min_over(self, lo, hi) -> np.ndarray:
        """A lower bound of the quadratic over each box (interval evaluation; 0 when the centre is inside)."""
        D = Interval(lo - self.center, hi - self.center)
        acc = Interval(np.zeros(len(lo)))
        d = lo.shape[1]
        for i in range(d):
            acc = acc + _col(D, i).square() * float(self.P[i, i])
            for j in range(i + 1, d):
                acc = acc + _col(D, i) * _col(D, j) * float(2 * self.P[i, j])
        return acc.lo

    def holds(self, lo, hi) -> np.ndarray:
        # a box reaching 1e-6 beyond E's bounding box has a vertex where the quadratic exceeds r (1 + 2e-6), far
        # above any rounding: it fails without the quadratic, which is evaluated only on the rest
        with np.errstate(invalid="ignore"):
            hw = self.half_widths() * (1 + 1e-6)
        hw = np.where(np.isfinite(hw), hw, np.inf)  # a P not positive definite bounds nothing
        near = np.all((lo >= self.center - hw) & (hi <= self.center + hw), axis=1)
        out = np.zeros(len(lo), dtype=bool)
        if near.any():
            out[near] = self.max_over(lo[near], hi[near]) <= self.r * (1 - MARGIN)
        return out

    def to_dict(self, names) -> dict:
        hw = self.half_widths()
        return {"kind": "ellipsoid", "description": "(x - center)' P (x - center) <= r", "center": self.center.tolist(),
                "P": self.P.tolist(), "r": self.r,
                "extent": {n: [float(c - h), float(c + h)] for n, c, h in zip(names, self.center, hw)}}


def _col(D: Interval, i: int) -> Interval:
    return Interval(D.lo[:, i], D.hi[:, i])


def riccati(closed: Closed, center, q, rw: float) -> np.ndarray:
    """P of the discrete LQR of the plant linearised at center (finite differences of the float step)."""
    dyn, d = closed.dyn, closed.dyn.dim
    c = np.asarray(center, dtype=np.float64)
    if closed.tree.discrete:
        acts = [0.0, float(closed.tree.discrete - 1)]
    else:
        u0 = float(closed.tree.tree.predict(dyn.float_observe(c[None, :]))[0])
        acts = [u0]
    h = 1e-6
    A = np.zeros((d, d))
    for a in acts:
        for j in range(d):
            e = np.zeros(d)
            e[j] = h
            A[:, j] += (dyn.float_step(c + e, [a])[0] - dyn.float_step(c - e, [a])[0]) / (2 * h) / len(acts)
    if closed.tree.discrete:
        B = (dyn.float_step(c, [acts[1]])[0] - dyn.float_step(c, [acts[0]])[0]).reshape(d, 1)
    else:
        du = 1e-4
        B = ((dyn.float_step(c, [acts[0] + du])[0] - dyn.float_step(c, [acts[0] - du])[0]) / (2 * du)).reshape(d, 1)
    P = scipy.linalg.solve_discrete_are(A, B, np.diag(np.asarray(q, dtype=np.float64)), np.array([[float(rw)]]))
    return (P + P.T) / 2


@dataclass
class InvariantResult:
    verdict: str  # "proved", "refuted", "unknown"
    ellipsoid: Ellipsoid | None
    copies: list  # periodic offsets (whole periods) the set is proved at
    trace: list  # per r tried: verdict, cells
    cells: int
    counterexample: dict | None = None


def prove_at(closed: Closed, E: Ellipsoid, *, grid: int, max_depth: int, max_splits: int, work: Work,
             target: Ellipsoid | None = None):
    """(verdict, cells checked, failing cell or None): every successor of E inside target (default E itself)."""
    target = E if target is None else target
    d = len(E.center)
    hw = E.half_widths() * (1 + 1e-9)
    edges = [np.linspace(c - h, c + h, grid + 1) for c, h in zip(E.center, hw)]
    idx = np.array(list(itertools.product(range(grid), repeat=d)))
    lo = np.column_stack([edges[j][idx[:, j]] for j in range(d)])
    hi = np.column_stack([edges[j][idx[:, j] + 1] for j in range(d)])
    depth = np.zeros(len(lo), dtype=np.int64)
    cells = 0
    scale = hw
    while len(lo):
        if work.exhausted:
            return "unknown (budget)", cells, None
        meets = E.min_over(lo, hi) <= E.r * (1 + MARGIN)
        lo, hi, depth = lo[meets], hi[meets], depth[meets]
        cells += len(lo)
        work.spend(len(lo))
        ok = _image_inside(closed, target, lo, hi, max_splits, scale)
        lo, hi, depth = lo[~ok], hi[~ok], depth[~ok]
        if not len(lo):
            return "proved", cells, None
        if np.any(depth >= max_depth):
            k = int(np.flatnonzero(depth >= max_depth)[0])
            return "unknown", cells, (lo[k], hi[k])
        j = np.argmax((hi - lo) / scale, axis=1)
        at = (lo[np.arange(len(lo)), j] + hi[np.arange(len(lo)), j]) / 2
        a, b, c, e = _split(lo, hi, j, at)
        lo, hi, depth = np.vstack([a, c]), np.vstack([b, e]), np.concatenate([depth + 1, depth + 1])
    return "proved", cells, None


def _image_inside(closed: Closed, E: Ellipsoid, lo, hi, max_splits: int, scale) -> np.ndarray:
    """Per cell: every successor of it, its leaves' pieces cut apart first, is inside E."""
    owner = np.arange(len(lo))
    alo, ahi, node = closed.actions(lo, hi)
    for _ in range(max_splits):
        mixed = node >= 0
        if not mixed.any():
            break
        dims, at = _cut(closed, lo[mixed], hi[mixed], node[mixed], scale)
        a, b, c, e = _split(lo[mixed], hi[mixed], dims, at)
        lo, hi = np.vstack([lo[~mixed], a, c]), np.vstack([hi[~mixed], b, e])
        owner = np.concatenate([owner[~mixed], owner[mixed], owner[mixed]])
        keep = np.all(lo <= hi, axis=1)
        lo, hi, owner = lo[keep], hi[keep], owner[keep]
        alo, ahi, node = closed.actions(lo, hi)
    with np.errstate(all="ignore"):
        try:
            nlo, nhi = closed.step(lo, hi, alo, ahi)
            good = np.isfinite(nlo).all(axis=1) & np.isfinite(nhi).all(axis=1)
            good &= E.holds(np.where(good[:, None], nlo, 0.0), np.where(good[:, None], nhi, 0.0))
        except ArithmeticError:
            good = np.zeros(len(lo), dtype=bool)
    ok = np.ones(int(owner.max()) + 1 if len(owner) else 0, dtype=bool)
    np.logical_and.at(ok, owner, good)
    return ok


def one_step_counterexample(closed: Closed, E: Ellipsoid, rng, n: int = 4000):
    """A float state in E whose float successor leaves E (E is then not invariant), or None."""
    d = len(E.center)
    Z = rng.normal(size=(n, d))
    Z /= np.linalg.norm(Z, axis=1, keepdims=True)
    Z *= rng.uniform(0, 1, size=(n, 1)) ** (1 / d)
    Z[: n // 3] /= np.linalg.norm(Z[: n // 3], axis=1, keepdims=True)
    L = np.linalg.cholesky(np.linalg.inv(E.P / E.r))
    X = E.center + (Z * (1 - 1e-9)) @ L.T
    return stepping_out(closed, X[E.gauge(X) <= 1], E.gauge)


def stepping_out(closed: Closed, X, gauge):
    """The float state of X whose float successor has the largest gauge above 1 (it leaves the set), or None."""
    Y = closed.dyn.float_step(X, closed.tree.float_action(closed.dyn.float_observe(X)))
    g = gauge(Y)
    if np.any(g > 1):
        i = int(np.argmax(g))
        return {"state": X[i].tolist(), "successor": Y[i].tolist(), "successor_gauge": float(g[i])}
    return None


def shifted(E: Ellipsoid, period: np.ndarray, k: int) -> Ellipsoid:
    """E moved by k whole periods along its periodic coordinates (2 pi, enclosed: the centre is a float)."""
    if k == 0:
        return E
    c = E.center.copy()
    per = period > 0
    c[per] = c[per] + float((Interval(float(k)) * TWO_PI).lo)
    return Ellipsoid(c, E.P, E.r)


def largest_invariant(closed: Closed, center, P, limits, contains, *, scales: int, grid: int, max_depth: int,
                      max_splits: int, copies, period, work: Work, rng) -> InvariantResult:
    """The largest r of a log grid whose ellipsoid fits the limits box, holds `contains`, and is proved invariant
    (at every periodic copy asked for)."""
    E1 = Ellipsoid(np.asarray(center, dtype=np.float64), np.asarray(P, dtype=np.float64), 1.0)
    lim_lo, lim_hi = (np.asarray(v, dtype=np.float64) for v in limits)
    hw1 = E1.half_widths()
    room = np.minimum(E1.center - lim_lo, lim_hi - E1.center)
    r_hi = float(np.min((room / hw1) ** 2)) * (1 - 1e-6)
    r_lo = 0.0 if contains is None else float(E1.max_over(np.atleast_2d(contains[0]), np.atleast_2d(contains[1]))[0])
    trace = []
    if r_hi <= 0 or r_lo > r_hi:
        return InvariantResult("refuted", None, [], [{"note": "no ellipsoid of this shape holds the box and fits "
                                                              "the limits", "r_min": r_lo, "r_max": r_hi}], 0)
    grid_r = np.geomspace(r_hi, max(r_lo, r_hi * 1e-3), scales) if scales > 1 else np.array([r_hi])
    total = 0
    first_cex = None
    for r in grid_r:
        E = Ellipsoid(E1.center, E1.P, float(r))
        cex = one_step_counterexample(closed, E, rng)
        if cex is not None:
            trace.append({"r": float(r), "verdict": "refuted", "counterexample": cex})
            first_cex = first_cex or cex
            continue
        verdict, done = "proved", 0
        for k in copies:
            v, n, _ = prove_at(closed, shifted(E, period, k), grid=grid, max_depth=max_depth, max_splits=max_splits,
                               work=work)
            done += n
            if v != "proved":
                verdict = v
                break
        total += done
        trace.append({"r": float(r), "verdict": verdict, "cells": done})
        if verdict == "proved":
            return InvariantResult("proved", E, list(copies), trace, total)
        if work.exhausted:
            break
    verdict = "refuted" if first_cex is not None and all(t["verdict"] == "refuted" for t in trace) else "unknown"
    return InvariantResult(verdict, None, [], trace, total, first_cex)
