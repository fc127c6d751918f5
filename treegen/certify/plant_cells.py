"""An invariant set of grid cells for a tree of class leaves over linear splits (a chattering bang-bang controller).

The state is gridded in coordinates z = T x whose first row is the tree's root split feature (the switching
function s), so a cell is cut exactly where the tree's action changes; the other rows are the modal coordinates of
the sliding dynamics (the plant linearised at the origin with the action's effect removed), in which the loop is
contractive cell by cell. Each reached cell's one-step image under every action the tree may take on it is an
outward-rounded box in z (a centred form of the plant's own float code over the cell, treegen.certify.centred),
and every cell that box meets is reached. From the cells meeting the start box this is iterated to a fixpoint: the
reached cells then hold every successor of their states, so they are an invariant set, and if each lies in the
safe set every trajectory from the start box is safe for all time (as SCOTS-style abstractions argue).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from treegen.certify.centred import CF, CentredOps, Undecided
from treegen.certify.interval import Interval
from treegen.errors import TreegenError
from treegen.tree import float32_le_bound

_EPS = 2.0 ** -52
_BITS = 15  # bits per coordinate of a cell key (4 coordinates in an int64): indices within +-2^14
_OFF = 1 << (_BITS - 1)


def _up(x):
    """x plus a relative slack above the rounding of a short sum of non-negative float terms."""
    return np.nextafter(x * (1 + 1e-12) + 1e-300, np.inf)


def _matmul(am, ar, bm, br):
    """Mid-radius product of interval matrices (broadcast over leading axes): (mid, rad) holding every product
    of members, with the float product's rounding bounded by n 2^-52 |am| |bm| (n the inner dimension)."""
    cm = am @ bm
    n = am.shape[-1]
    rad = np.abs(am) @ br + ar @ np.abs(bm) + ar @ br + (n + 2) * _EPS * (np.abs(am) @ np.abs(bm))
    return cm, _up(_up(rad) + 1e-300)


@dataclass
class Coordinates:
    """z = T x (T a float matrix, applied exactly in reals) and an enclosure [ti_m +- ti_r] of T's exact inverse."""

    T: np.ndarray
    ti_m: np.ndarray
    ti_r: np.ndarray

    @staticmethod
    def of(T: np.ndarray) -> "Coordinates":
        T = np.asarray(T, dtype=np.float64)
        R = np.linalg.inv(T)
        em, er = _matmul(R, np.zeros_like(R), T, np.zeros_like(T))  # R T; E = I - R T
        e = float(_up(np.max(np.sum(np.abs(np.eye(len(T)) - em) + er, axis=1))))
        if not e < 0.5:
            raise TreegenError("cells: the coordinate matrix is too ill-conditioned to invert soundly")
        # T^-1 - R = (I - E)^-1 E R, so every entry is within e / (1 - e) ||R||_inf of R's
        rad = float(_up(e / (1 - e) * _up(np.max(np.sum(np.abs(R), axis=1)))))
        return Coordinates(T, R, np.full_like(R, rad))

    def to_x(self, zm, zr):
        """The x-box (mid, rad) of the z-boxes zm +- zr (rows)."""
        m, r = _matmul(zm[:, None, :], zr[:, None, :], self.ti_m.T, self.ti_r.T)
        return m[:, 0], r[:, 0]


def switching_coordinates(closed, plant) -> tuple[Coordinates, dict]:
    """T: the root split's feature as z0, then the modal coordinates of the sliding dynamics at the origin."""
    tree = closed.tree.tree
    dyn = closed.dyn
    d = dyn.dim
    feats = [_linear(tree, k, dyn) for k in sorted({nd.feature for nd in tree.nodes if not nd.is_leaf})]
    root = tree.nodes[0]
    if root.is_leaf:
        raise TreegenError("cells: the tree is one leaf; it has no switching function")
    w = _linear(tree, root.feature, dyn)[0]
    x0 = np.zeros(d)
    A = np.empty((d, d))
    for j in range(d):  # central differences of the float equations under the first action
        e = np.zeros(d)
        e[j] = 1e-6
        A[:, j] = (dyn.float_step(x0 + e, [0])[0] - dyn.float_step(x0 - e, [0])[0]) / 2e-6
    B = dyn.float_step(x0, [plant.action.n - 1])[0] - dyn.float_step(x0, [0])[0]
    # rows orthogonal to B (so the action does not move them), then the sliding dynamics' real modal basis
    _, _, vt = np.linalg.svd(B[None, :])
    N = vt[1:]
    T0 = np.vstack([w, N])
    Az = T0 @ A @ np.linalg.inv(T0)
    ev, V = np.linalg.eig(Az[1:, 1:])
    order = np.argsort(-np.abs(ev), kind="stable")
    ev, V = ev[order], V[:, order]
    cols, k = [], 0
    while k < len(ev):  # the real modal basis: a complex pair gives its eigenvector's real and imaginary parts
        if abs(ev[k].imag) > 0:
            cols += [V[:, k].real, V[:, k].imag]
            k += 2
        else:
            cols.append(V[:, k].real)
            k += 1
    V = np.column_stack(cols)
    V /= np.max(np.abs(V), axis=0)
    T = np.vstack([w, np.linalg.inv(V) @ N])
    # a box grid contracts a mode only if its block's infinity norm is below 1: a complex pair a +- ib has |a| + |b|
    box_norm = float(np.max(np.sum(np.abs(np.linalg.inv(V) @ Az[1:, 1:] @ V), axis=1)))
    return Coordinates.of(T), {"sliding_poles": [[float(v.real), float(v.imag)] for v in ev],
                               "box_norm": box_norm, "features": len(feats)}


def _linear(tree, k: int, dyn):
    """A split feature as (coefficients over the state, bias); only linear features of float32(state) qualify."""
    f = tree.features[k]
    if f.products:
        raise TreegenError(f"cells: feature {f.name!r} has products; the cell method reads linear splits only")
    w = np.zeros(dyn.dim)
    for i, c in f.terms:
        j = dyn.obs_state[i] if dyn.obs_state else i
        if j < 0:
            raise TreegenError(f"cells: feature {f.name!r} reads an observation that is not a state")
        w[j] += c
    return w, float(f.bias)


@dataclass
class Grid:
    """Cells [origin + k h, origin + (k + 1) h] in z (h and origin dyadic, so every bound is exact)."""

    origin: np.ndarray
    h: np.ndarray

    def __post_init__(self):
        if len(self.h) * _BITS > 63:
            raise TreegenError(f"cells: a {len(self.h)}-state grid does not fit the cell keys (at most 4 states)")

    def keys(self, k: np.ndarray) -> np.ndarray:
        return ((k + _OFF).astype(np.int64) << (np.arange(k.shape[1]) * _BITS)).sum(axis=1)

    def index(self, keys: np.ndarray, d: int) -> np.ndarray:
        return np.stack([((keys >> (j * _BITS)) & ((1 << _BITS) - 1)) - _OFF for j in range(d)], axis=1)

    def box(self, k: np.ndarray):
        return self.origin + k * self.h, self.origin + (k + 1) * self.h

    def meeting(self, lo: np.ndarray, hi: np.ndarray, limit: int):
        """Keys of every cell each box [lo, hi] meets (a boundary counts for both sides); None past `limit`."""
        klo = np.floor((lo - self.origin) / self.h).astype(np.int64)
        khi = np.floor((hi - self.origin) / self.h).astype(np.int64)
        klo -= self.origin + klo * self.h > lo  # the division's rounding: the cell bounds themselves decide
        khi += self.origin + (khi + 1) * self.h < hi
        ext = khi - klo + 1
        total = np.prod(ext, axis=1)
        if total.sum() > limit or klo.min(initial=0) <= -_OFF or khi.max(initial=0) >= _OFF - 1:
            return None  # too many cells, or an index past the keys' range (never wrapped into another cell)
        rep = np.repeat(np.arange(len(lo)), total)
        local = np.arange(total.sum()) - np.repeat(np.cumsum(total) - total, total)
        k = np.empty((len(rep), lo.shape[1]), dtype=np.int64)
        for j in range(lo.shape[1]):
            e = ext[rep, j]
            k[:, j] = klo[rep, j] + local % e
            local = local // e
        return self.keys(k)


@dataclass
class CellResult:
    verdict: str  # "invariant" (a fixpoint, every cell safe), "unsafe", "left the grid", "budget"
    cells: int  # cells reached
    images: int  # cell pieces mapped (the work)
    rounds: int
    x_lo: np.ndarray | None = None  # the reached cells' hull in the state
    x_hi: np.ndarray | None = None
    start_cells: int = 0
    why: str = ""
    unsafe_cell: list | None = None


class CellAbstraction:
    """The closed loop over grid cells in switching coordinates."""

    def __init__(self, closed, plant, coords: Coordinates, grid: Grid, max_splits: int = 2):
        self.closed, self.dyn, self.c, self.grid = closed, closed.dyn, coords, grid
        self.max_splits = max_splits
        tree = closed.tree.tree
        self.splits = {}
        for nd in tree.nodes:
            if not nd.is_leaf and nd.feature not in self.splits:
                w, bias = _linear(tree, nd.feature, self.dyn)
                zc = w @ coords.ti_m  # the feature over z: zc +- |w| ti_r
                zr = _up(np.abs(w) @ coords.ti_r)
                exact = np.allclose(w, coords.T[0], rtol=0, atol=0)
                self.splits[nd.feature] = (w, bias, zc, zr, exact)
        for nd in tree.nodes:
            if nd.is_leaf and nd.is_affine:
                raise TreegenError("cells: the tree has affine leaves; the cell method reads class leaves only")

    # --- the tree over z-boxes -------------------------------------------------------------------------------
    def _feature_ranges(self, zlo, zhi, xm, xr):
        out = {}
        for k, (w, bias, zc, zr, exact) in self.splits.items():
            mag = np.abs(xm) + xr
            aw = np.abs(w)
            # float32(observation) and the float64 sum: within 2^-23 and 2^-45 of the magnitudes (with slack)
            delta = _up(2.0 ** -23 * (mag @ aw) + 2.0 ** -45 * (abs(bias) + mag @ aw) + 2.0 ** -140 * aw.sum())
            if exact:
                lo, hi = zlo[:, 0], zhi[:, 0]
            else:
                m, r = (zlo + zhi) / 2, _up((zhi - zlo) / 2)
                cm, cr = _matmul(m[:, None, :], r[:, None, :], zc[:, None], zr[:, None])
                lo, hi = cm[:, 0, 0] - cr[:, 0, 0], cm[:, 0, 0] + cr[:, 0, 0]
            out[k] = (np.nextafter(lo + bias - delta, -np.inf), np.nextafter(hi + bias + delta, np.inf))
        return out

    def _route(self, zlo, zhi):
        xm, xr = self.c.to_x((zlo + zhi) / 2, _up((zhi - zlo) / 2))
        ranges = self._feature_ranges(zlo, zhi, xm, xr)
        dummy = (Interval(np.zeros(len(zlo))),)
        reach, first = self.closed.tree.route(dummy, ranges)
        return reach, first, ranges

    def pieces(self, zlo, zhi, owners: bool = False):
        """Sub-boxes of the cells on which the tree is one leaf, cut where it is not, and the leaf (column) of each;
        a piece still mixed after `max_splits` cuts comes once per leaf it may reach. owners: also the index of
        each piece's cell."""
        out_lo, out_hi, out_leaf, out_own = [], [], [], []
        lo, hi, own = zlo, zhi, np.arange(len(zlo))
        for depth in range(self.max_splits + 1):
            reach, first, ranges = self._route(lo, hi)
            mixed = reach.sum(axis=1) > 1
            one = ~mixed
            out_lo.append(lo[one])
            out_hi.append(hi[one])
            out_leaf.append(np.argmax(reach[one], axis=1))
            out_own.append(own[one])
            if not mixed.any():
                break
            lo, hi, reach, first, own = lo[mixed], hi[mixed], reach[mixed], first[mixed], own[mixed]
            if depth == self.max_splits:
                for j in range(reach.shape[1]):
                    out_lo.append(lo[reach[:, j]])
                    out_hi.append(hi[reach[:, j]])
                    out_leaf.append(np.full(int(reach[:, j].sum()), j))
                    out_own.append(own[reach[:, j]])
                break
            lo, hi, src = self._cut(lo, hi, first)
            own = own[src]
        out = np.vstack(out_lo), np.vstack(out_hi), np.concatenate(out_leaf)
        return (*out, np.concatenate(out_own)) if owners else out

    def _cut(self, lo, hi, first):
        """Cut each box at its first mixed node: at the threshold (its float band apart) on the coordinate the
        feature is, else bisected through the side the feature varies most along; and each piece's box (row)."""
        nodes = self.closed.tree.tree.nodes
        new_lo, new_hi, src = [], [], []
        for nid in np.unique(first):
            sel = first == nid
            rows_of = np.flatnonzero(sel)
            nd = nodes[nid]
            w, bias, zc, zr, exact = self.splits[nd.feature]
            a, b = lo[sel], hi[sel]
            if exact:  # three pieces: surely left, the float band around the threshold, surely right
                xm, xr = self.c.to_x((a + b) / 2, _up((b - a) / 2))
                mag = np.abs(xm) + xr
                delta = _up(2.0 ** -23 * (mag @ np.abs(w)) + 2.0 ** -45 * (abs(bias) + mag @ np.abs(w))
                            + 2.0 ** -140 * np.abs(w).sum())
                t = self.closed.tree.bounds[nid] - bias
                cuts = [np.clip(np.nextafter(t - 2 * delta, -np.inf), a[:, 0], b[:, 0]),
                        np.clip(np.nextafter(t + 2 * delta, np.inf), a[:, 0], b[:, 0])]
                edges = [a[:, 0], cuts[0], cuts[1], b[:, 0]]
                for p in range(3):
                    keep = edges[p + 1] > edges[p]
                    pl, ph = a[keep].copy(), b[keep].copy()
                    pl[:, 0], ph[:, 0] = edges[p][keep], edges[p + 1][keep]
                    new_lo.append(pl)
                    new_hi.append(ph)
                    src.append(rows_of[keep])
            else:
                j = np.argmax((b - a) * np.abs(zc)[None, :], axis=1)
                rows = np.arange(len(a))
                mid = (a[rows, j] + b[rows, j]) / 2
                b1, a2 = b.copy(), a.copy()
                b1[rows, j], a2[rows, j] = mid, mid
                new_lo += [a, a2]
                new_hi += [b1, b]
                src += [rows_of, rows_of]
        return np.vstack(new_lo), np.vstack(new_hi), np.concatenate(src)

    # --- one step ----------------------------------------------------------------------------------------------
    def images(self, zlo, zhi, leaf):
        """The z-box holding every float successor of each piece under its leaf's action."""
        n, d = zlo.shape
        zm = (zlo + zhi) / 2
        zr = _up(np.maximum(zhi - zm, zm - zlo))
        xm, xr = self.c.to_x(zm, zr)
        xc = zm @ self.c.ti_m.T  # a float point near the centre: the expansion point
        lo = np.minimum(np.nextafter(xm - xr, -np.inf), xc)
        hi = np.maximum(np.nextafter(xm + xr, np.inf), xc)
        # e = T^-1 zc - xc, an interval: x - xc = T^-1 (z - zc) + e
        em, er = _matmul(zm[:, None, :], np.zeros((n, 1, d)), self.c.ti_m.T, self.c.ti_r.T)
        em, er = em[:, 0] - xc, _up(er[:, 0] + _EPS * np.abs(xc))
        ops = CentredOps(d, n)
        states = []
        for j in range(d):
            unit = np.zeros((d, n))
            unit[j] = 1.0
            states.append(CF(Interval(xc[:, j]), Interval(unit), Interval(lo[:, j], hi[:, j])))
        leaf_ids = self.closed.tree.leaf_ids
        values = np.array([self.closed.tree.tree.nodes[i].value for i in leaf_ids])[leaf]
        u = self.closed.tree.as_index(Interval(values))
        y = self.dyn.step(tuple(states), u, ops)
        y = [ops.const(v) for v in y]
        # f(x) in m + D (x - xc): m (n, d) and D (n, d_out, d_in) as mid +- rad
        mm = np.stack([(v.m.lo + v.m.hi) / 2 for v in y], axis=1)
        mr = _up(np.stack([(v.m.hi - v.m.lo) / 2 for v in y], axis=1))
        Dm = np.stack([(v.d.lo + v.d.hi).T / 2 for v in y], axis=1)
        Dr = _up(np.stack([(v.d.hi - v.d.lo).T / 2 for v in y], axis=1))
        T = self.c.T
        # z+ = T m + T D e + (T D T^-1) (z - zc)
        cm, cr = _matmul(np.broadcast_to(T, (n, d, d)), np.zeros((n, d, d)), mm[:, :, None], mr[:, :, None])
        TDm, TDr = _matmul(np.broadcast_to(T, (n, d, d)), np.zeros((n, d, d)), Dm, Dr)
        em2, er2 = _matmul(TDm, TDr, em[:, :, None], er[:, :, None])
        Gm, Gr = _matmul(TDm, TDr, np.broadcast_to(self.c.ti_m, (n, d, d)), np.broadcast_to(self.c.ti_r, (n, d, d)))
        rad = _up(cr[:, :, 0] + np.abs(em2[:, :, 0]) + er2[:, :, 0] + _up((np.abs(Gm) + Gr) @ zr[:, :, None])[:, :, 0])
        mid = cm[:, :, 0]
        return np.nextafter(mid - rad, -np.inf), np.nextafter(mid + rad, np.inf)

    def x_hull(self, zlo, zhi):
        xm, xr = self.c.to_x((zlo + zhi) / 2, _up((zhi - zlo) / 2))
        return np.nextafter(xm - xr, -np.inf), np.nextafter(xm + xr, np.inf)

    # --- the fixpoint -----------------------------------------------------------------------------------------
    def start_keys(self, s_lo, s_hi, limit: int, parts: int = 8):
        """Cells meeting the start box, from its z-hulls cut `parts` ways per state (a superset: every cell that
        holds a start state, and a few more)."""
        d = len(s_lo)
        grid_k = np.stack(np.meshgrid(*[np.arange(parts)] * d, indexing="ij"), axis=-1).reshape(-1, d)
        w = (s_hi - s_lo) / parts
        lo = np.where(grid_k == 0, s_lo, s_lo + grid_k * w)
        hi = np.where(grid_k == parts - 1, s_hi, s_lo + (grid_k + 1) * w)
        lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
        lo, hi = np.nextafter(lo, -np.inf), np.nextafter(hi, np.inf)  # the sub-boxes' rounding: they cover the box
        xm, xr = (lo + hi) / 2, _up((hi - lo) / 2)
        zm, zr = _matmul(xm[:, None, :], xr[:, None, :], self.c.T.T, np.zeros_like(self.c.T.T))
        zlo, zhi = np.nextafter(zm[:, 0] - zr[:, 0], -np.inf), np.nextafter(zm[:, 0] + zr[:, 0], np.inf)
        keys = self.grid.meeting(zlo, zhi, limit * 64)
        if keys is None:
            return None
        keys = np.unique(keys)
        clo, chi = self.grid.box(self.grid.index(keys, d))
        hlo, hhi = self.x_hull(clo, chi)
        return keys[np.all((hlo <= s_hi) & (hhi >= s_lo), axis=1)]

    def _hulls(self, keys, safe_lo, safe_hi):
        """The cells of `keys`, their state hulls, and the first cell whose hull leaves the safe set (-1: none)."""
        clo, chi = self.grid.box(self.grid.index(keys, len(safe_lo)))
        hlo, hhi = self.x_hull(clo, chi)
        bad = np.any((hlo < safe_lo) | (hhi > safe_hi), axis=1)
        return clo, chi, hlo, hhi, int(np.argmax(bad)) if bad.any() else -1

    def _successors(self, clo, chi, images: int, budget: int):
        """(work so far, the keys the cells' images meet, or None and (verdict, why) where that fails)."""
        plo, phi, leaf = self.pieces(clo, chi)
        images += len(plo)
        if images > budget:
            return images, None, ("budget", f"the budget of {budget} cell images ran out")
        try:
            ilo, ihi = self.images(plo, phi, leaf)
        except (Undecided, ArithmeticError) as e:
            return images, None, ("left the grid", f"a cell's image is not enclosed: {e}")
        marked = self.grid.meeting(ilo, ihi, 64 * len(ilo))
        if marked is None:
            return images, None, ("left the grid", "a cell's image spans more than 64 cells or leaves the grid's "
                                                   "range")
        return images, np.unique(marked), None

    def fixpoint(self, s_lo, s_hi, safe_lo, safe_hi, budget: int, max_cells: int, chunk: int = 20000,
                 progress=None) -> CellResult:
        """Cells reached from the start box until no image meets a new one: then they are an invariant set."""
        d = len(s_lo)
        start = self.start_keys(s_lo, s_hi, max_cells)
        if start is None:
            return CellResult("budget", 0, 0, 0, why="the start box meets more cells than max_cells")
        reached = np.sort(start)
        todo = reached
        images = rounds = 0
        x_lo, x_hi = np.full(d, np.inf), np.full(d, -np.inf)
        while len(todo):
            rounds += 1
            fresh = []
            for c0 in range(0, len(todo), chunk):
                clo, chi, hlo, hhi, bad = self._hulls(todo[c0: c0 + chunk], safe_lo, safe_hi)
                if bad >= 0:
                    return CellResult("unsafe", len(reached), images, rounds, x_lo, x_hi, len(start),
                                      "a reached cell's state hull leaves the safe set",
                                      [hlo[bad].tolist(), hhi[bad].tolist()])
                x_lo, x_hi = np.minimum(x_lo, hlo.min(axis=0)), np.maximum(x_hi, hhi.max(axis=0))
                images, marked, failed = self._successors(clo, chi, images, budget)
                if failed:
                    return CellResult(failed[0], len(reached), images, rounds, x_lo, x_hi, len(start), failed[1])
                new = marked[~np.isin(marked, reached, assume_unique=True)]
                if len(new):
                    fresh.append(new)
                    reached = np.union1d(reached, new)
                    if len(reached) > max_cells:
                        return CellResult("budget", len(reached), images, rounds, x_lo, x_hi, len(start),
                                          f"more than {max_cells} cells reached")
            todo = np.unique(np.concatenate(fresh)) if fresh else np.zeros(0, dtype=np.int64)
            if progress is not None:
                progress(rounds, len(reached), len(todo), images)
        return CellResult("invariant", len(reached), images, rounds, x_lo, x_hi, len(start))

    def steps(self, s_lo, s_hi, safe_lo, safe_hi, horizon: int, budget: int, max_cells: int,
              chunk: int = 20000, progress=None) -> CellResult:
        """The cells holding the states of step k = 0..horizon (each step's cells are those its predecessors'
        images meet), every one checked safe; `rounds` is the number of steps proved safe."""
        d = len(s_lo)
        now = self.start_keys(s_lo, s_hi, max_cells)
        if now is None:
            return CellResult("budget", 0, 0, 0, why="the start box meets more cells than max_cells")
        start, images, most = len(now), 0, len(now)
        x_lo, x_hi = np.full(d, np.inf), np.full(d, -np.inf)
        for k in range(horizon + 1):
            nxt = []
            for c0 in range(0, len(now), chunk):
                clo, chi, hlo, hhi, bad = self._hulls(now[c0: c0 + chunk], safe_lo, safe_hi)
                if bad >= 0:
                    return CellResult("unsafe", most, images, k - 1, x_lo, x_hi, start,
                                      f"a cell of step {k} has a state hull leaving the safe set",
                                      [hlo[bad].tolist(), hhi[bad].tolist()])
                x_lo, x_hi = np.minimum(x_lo, hlo.min(axis=0)), np.maximum(x_hi, hhi.max(axis=0))
                if k == horizon:
                    continue
                images, marked, failed = self._successors(clo, chi, images, budget)
                if failed:
                    return CellResult(failed[0], most, images, k, x_lo, x_hi, start, f"{failed[1]} (step {k + 1})")
                nxt.append(marked)
            if k == horizon:
                break
            now = np.unique(np.concatenate(nxt))
            most = max(most, len(now))
            if progress is not None:
                progress(k + 1, len(now), images)
            if len(now) > max_cells:
                return CellResult("budget", most, images, k, x_lo, x_hi, start,
                                  f"more than {max_cells} cells at step {k + 1}")
        return CellResult("safe", most, images, horizon, x_lo, x_hi, start)
