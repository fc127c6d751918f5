"""A sliding set of a chattering bang-bang tree: S = {|s| <= sigma, |n_i| <= r_i} in coordinates z = T x whose first
row is the tree's root split feature s and whose other rows n span the sliding dynamics (spec rows, e.g. orthogonal
to the action's effect). S is one-step invariant when every cell of a grid over S, cut where the tree's action
changes, has its outward-rounded image box in z (plant_cells' centred form of the plant's float code) inside S;
cells that fail are bisected down to `max_depth`. A float state of S whose float successor leaves S refutes it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from treegen.certify.centred import Undecided
from treegen.certify.plant_cells import CellAbstraction, Coordinates, _linear, _matmul, _up
from treegen.certify.plant_reach import Work
from treegen.errors import TreegenError


@dataclass
class SlidingSet:
    coords: Coordinates
    half: np.ndarray  # (sigma, r_1, ..): S's half-widths in z

    def z_box(self, lo, hi):
        """Outward-rounded z-boxes of the state boxes [lo, hi] (rows)."""
        xm, xr = (lo + hi) / 2, _up((hi - lo) / 2)
        T = self.coords.T
        zm, zr = _matmul(xm[:, None, :], xr[:, None, :], T.T, np.zeros_like(T.T))
        return np.nextafter(zm[:, 0] - zr[:, 0], -np.inf), np.nextafter(zm[:, 0] + zr[:, 0], np.inf)

    def holds(self, lo, hi) -> np.ndarray:
        """Per state box: it lies inside S."""
        zlo, zhi = self.z_box(np.atleast_2d(lo), np.atleast_2d(hi))
        return np.all((zlo >= -self.half) & (zhi <= self.half), axis=1)

    def gauge(self, X) -> np.ndarray:
        """max_i |z_i| / half_i per state (float): above 1 is outside S."""
        return np.max(np.abs(np.atleast_2d(X) @ self.coords.T.T) / self.half, axis=1)

    def extent(self):
        """S's hull in the state (outward-rounded)."""
        zm, zr = np.zeros((1, len(self.half))), self.half[None, :]
        xm, xr = self.coords.to_x(zm, zr)
        return np.nextafter(xm[0] - xr[0], -np.inf), np.nextafter(xm[0] + xr[0], np.inf)

    def to_dict(self, names) -> dict:
        lo, hi = self.extent()
        return {"kind": "sliding set", "description": "|T x| <= half, row by row (T's first row: the tree's switching "
                "function s; half: sigma, then the radii)", "T": self.coords.T.tolist(), "half": self.half.tolist(),
                "extent": {n: [float(a), float(b)] for n, a, b in zip(names, lo, hi)}}


def sliding_set(closed, rows, sigma: float, radii) -> SlidingSet:
    """S from the tree's root split (its feature over the state is T's first row), the spec's rows and half-widths."""
    tree = closed.tree.tree
    if tree.nodes[0].is_leaf:
        raise TreegenError("sliding set: the tree is one leaf; it has no switching function")
    w, _ = _linear(tree, tree.nodes[0].feature, closed.dyn)
    T = np.vstack([w, np.asarray(rows, dtype=np.float64)])
    if abs(np.linalg.det(T)) < 1e-12 * np.prod(np.linalg.norm(T, axis=1)):
        raise TreegenError("sliding set: the root split's feature and the rows are not independent")
    return SlidingSet(Coordinates.of(T), np.array([sigma, *radii], dtype=np.float64))


@dataclass
class SlidingResult:
    verdict: str  # "proved", "refuted", "unknown", "unknown (budget)"
    cells: int  # cell pieces mapped (the work)
    depth: int  # the deepest bisection used
    failing_cell: list | None = None  # a z-cell at max_depth whose image leaves S
    counterexample: dict | None = None


def prove_invariant(closed, plant, S: SlidingSet, divisions, *, max_depth: int, max_splits: int,
                    work: Work) -> SlidingResult:
    """Every cell of the grid over S (bisected where it fails) maps inside S under every action the tree may take."""
    ab = CellAbstraction(closed, plant, S.coords, None, max_splits=max_splits)
    d = len(S.half)
    h = 2 * S.half / np.asarray(divisions, dtype=np.float64)
    k = np.stack(np.meshgrid(*[np.arange(m) for m in divisions], indexing="ij"), axis=-1).reshape(-1, d)
    edges = [np.linspace(-S.half[j], S.half[j], divisions[j] + 1) for j in range(d)]
    lo = np.column_stack([edges[j][k[:, j]] for j in range(d)])
    hi = np.column_stack([edges[j][k[:, j] + 1] for j in range(d)])
    for depth in range(max_depth + 1):
        # cells of one depth share one shape, so a piece's owner is the cell its centre falls in
        failed = np.zeros(len(lo), dtype=bool)
        for c0 in range(0, len(lo), 20000):
            if work.exhausted:
                return SlidingResult("unknown (budget)", work.spent, depth)
            clo, chi = lo[c0: c0 + 20000], hi[c0: c0 + 20000]
            plo, phi, leaf = ab.pieces(clo, chi)
            work.spend(len(plo))
            owner = _owner(clo, chi, (plo + phi) / 2)
            try:
                ilo, ihi = ab.images(plo, phi, leaf)
                ok = np.all((ilo >= -S.half) & (ihi <= S.half), axis=1)
            except (Undecided, ArithmeticError):
                ok = np.zeros(len(plo), dtype=bool)
            np.logical_or.at(failed[c0: c0 + 20000], owner[~ok], True)
        lo, hi = lo[failed], hi[failed]
        if not len(lo):
            return SlidingResult("proved", work.spent, depth)
        if depth == max_depth:
            return SlidingResult("unknown", work.spent, depth, [lo[0].tolist(), hi[0].tolist()])
        h = h.copy()
        j = int(np.argmax(h / S.half))  # the same side for every cell of this depth: they keep one shape
        h[j] /= 2
        mid = (lo[:, j] + hi[:, j]) / 2
        lo2, hi1 = lo.copy(), hi.copy()
        lo2[:, j], hi1[:, j] = mid, mid
        lo, hi = np.vstack([lo, lo2]), np.vstack([hi1, hi])
    return SlidingResult("unknown", work.spent, max_depth)


def _owner(clo, chi, centres) -> np.ndarray:
    """Index of the cell (equal-shaped, disjoint interiors) holding each piece's centre."""
    h = chi[0] - clo[0]
    base = clo.min(axis=0)
    cell_k = np.rint((clo - base) / h).astype(np.int64)
    piece_k = np.floor((centres - base) / h).astype(np.int64)
    span = cell_k.max(axis=0) + 2
    key = lambda k: np.ravel_multi_index(tuple(np.clip(k, 0, span - 1).T), span)  # noqa: E731
    ck = key(cell_k)
    order = np.argsort(ck, kind="stable")
    pos = np.searchsorted(ck[order], key(piece_k))
    owner = order[np.clip(pos, 0, len(order) - 1)]
    inside = np.all((clo[owner] <= centres) & (centres <= chi[owner]), axis=1)
    if not inside.all():
        raise AssertionError("a cell piece lies outside its cell")
    return owner


def one_step_counterexample(closed, S: SlidingSet, rng, n: int = 20000):
    """A float state in S whose float successor leaves S (S is then not invariant), or None."""
    d = len(S.half)
    Z = rng.uniform(-1, 1, size=(n, d))
    k = rng.integers(0, d, size=n // 2)
    Z[np.arange(n // 2), k] = np.sign(Z[np.arange(n // 2), k])  # half of them on a face
    X = (Z * S.half * (1 - 1e-9)) @ np.linalg.inv(S.coords.T).T
    X = X[S.gauge(X) <= 1]
    a = closed.tree.float_action(closed.dyn.float_observe(X))
    Y = closed.dyn.float_step(X, a)
    g = S.gauge(Y)
    if np.any(g > 1):
        i = int(np.argmax(g))
        return {"state": X[i].tolist(), "successor": Y[i].tolist(), "successor_gauge": float(g[i])}
    return None
