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
from treegen.certify.plant_cells import CellAbstraction, Coordinates, _matmul, _up, switching_coordinates
from treegen.certify.plant_invariant import stepping_out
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

    def sample(self, rng, n: int, faces: bool = False) -> np.ndarray:
        """n float states uniform in S (a hair inside), or each on a face of it chosen at random."""
        d = len(self.half)
        Z = rng.uniform(-1, 1, size=(n, d))
        if faces:
            Z[np.arange(n), rng.integers(0, d, size=n)] = rng.choice([-1.0, 1.0], size=n)
        return (Z * self.half * (1 - 1e-9)) @ np.linalg.inv(self.coords.T).T

    def vertices(self) -> np.ndarray:
        """The vertices of S's two halves either side of s = 0 (a hair inside): where a nearly affine step on each
        half has its extremes."""
        d = len(self.half)
        corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * (d - 1), indexing="ij")).reshape(d - 1, -1).T
        Z = np.vstack([np.column_stack([np.full(len(corners), side), corners]) for side in (-1, -1e-9, 1e-9, 1)])
        return (Z * self.half * (1 - 1e-9)) @ np.linalg.inv(self.coords.T).T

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


def sliding_set(closed, plant, sigma: float | None, radii, margin: float, rng) -> tuple[SlidingSet, dict]:
    """S in the switching coordinates of plant_cells (the root split, then the sliding dynamics' modal basis): the
    given half-widths, or the designed ones (design below), and what the coordinates are."""
    if closed.tree.tree.nodes[0].is_leaf:
        raise TreegenError("sliding set: the tree is one leaf; it has no switching function")
    try:
        coords, meta = switching_coordinates(closed, plant)
    except TreegenError as e:
        raise TreegenError(f"sliding set: {str(e).removeprefix('cells: ')}") from None
    if any(abs(p[1]) > 0 for p in meta["sliding_poles"]):
        raise TreegenError("sliding set: the sliding dynamics have complex poles; a box of modal coordinates needs "
                           "real ones")
    if sigma is None:
        half = design(closed, coords, margin, rng)
    else:
        half = np.array([sigma, *radii], dtype=np.float64)
        if len(half) != len(coords.T):
            raise TreegenError(f"sliding set: radii: expected {len(coords.T) - 1} numbers")
    return SlidingSet(coords, half), meta


def design(closed, coords: Coordinates, margin: float, rng, rounds: int = 8) -> np.ndarray:
    """Half-widths from the linearised one-step bound in z, each forcing term times `margin`: the slab sigma >=
    push + |beta| r + h_s, the box r_i (1 - |lambda_i|) >= |a_i| sigma + sum_j |G_ij| r_j + h_i, where h bounds
    the nonlinear rest, sampled in floats on the set (its vertices on both sides of s = 0, and random states)."""
    dyn, T = closed.dyn, coords.T
    d = len(T)
    Ti = np.linalg.inv(T)
    G = np.empty((d, d))
    for j in range(d):  # central differences of the float step in z, under the first action
        e = Ti[:, j] * 1e-6
        G[:, j] = T @ (dyn.float_step(e, [0])[0] - dyn.float_step(-e, [0])[0]) / 2e-6
    F0 = np.vstack([dyn.float_step(np.zeros(d), [0])[0], dyn.float_step(np.zeros(d), [1])[0]])  # f(0, u)
    push = float(np.abs(T @ (F0[1] - F0[0]))[0]) / 2
    lam, a, beta = np.abs(np.diag(G)[1:]), np.abs(G[1:, 0]), np.abs(G[0, 1:])
    off = np.abs(G[1:, 1:]) - np.diag(lam)
    if not np.all(lam < 1):
        raise TreegenError("sliding set: a sliding pole is not inside the unit circle")
    Z = rng.uniform(-1, 1, size=(2000, d))
    h = np.zeros(d)
    for _ in range(rounds):
        sigma, r = push, np.zeros(d - 1)
        for _ in range(10000):  # a monotone fixed point: stop where the floats stop moving
            r_next = margin * (a * sigma + off @ r + h[1:]) / (1 - lam)
            sigma_next = margin * (push + beta @ r_next + h[0])
            if sigma_next == sigma and np.array_equal(r_next, r):
                break
            sigma, r = sigma_next, r_next
        if not (np.isfinite(sigma) and sigma < 1e6):
            raise TreegenError("sliding set: the designed set grows without bound (the slab's coupling to the "
                               "sliding dynamics is too strong for this tree)")
        half = np.concatenate([[sigma], r])
        X = np.vstack([SlidingSet(coords, half).vertices(), (Z * half) @ Ti.T])
        act = closed.tree.float_action(dyn.float_observe(X))
        lin = X @ (Ti @ G @ T).T + F0[act.astype(np.int64)]
        h = np.max(np.abs((dyn.float_step(X, act) - lin) @ T.T), axis=0)
    return half


@dataclass
class SlidingResult:
    verdict: str  # "proved", "refuted", "unknown", "unknown (budget)"
    cells: int  # cell pieces mapped (the work)
    depth: int  # the deepest bisection used
    failing_cell: list | None = None  # a z-cell at max_depth whose image leaves S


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
        failed = np.zeros(len(lo), dtype=bool)
        for c0 in range(0, len(lo), 20000):
            if work.exhausted:
                return SlidingResult("unknown (budget)", work.spent, depth)
            clo, chi = lo[c0: c0 + 20000], hi[c0: c0 + 20000]
            plo, phi, leaf, owner = ab.pieces(clo, chi, owners=True)
            work.spend(len(plo))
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
        j = int(np.argmax(h / S.half))  # every cell of this depth is cut on one side, the widest relative to S
        h[j] /= 2
        mid = (lo[:, j] + hi[:, j]) / 2
        lo2, hi1 = lo.copy(), hi.copy()
        lo2[:, j], hi1[:, j] = mid, mid
        lo, hi = np.vstack([lo, lo2]), np.vstack([hi1, hi])
    return SlidingResult("unknown", work.spent, max_depth)


def one_step_counterexample(closed, S: SlidingSet, rng, n: int = 20000):
    """A float state in S whose float successor leaves S (S is then not invariant), or None."""
    X = np.vstack([S.vertices(), S.sample(rng, n // 2, faces=True), S.sample(rng, n - n // 2)])
    return stepping_out(closed, X[S.gauge(X) <= 1], S.gauge)
