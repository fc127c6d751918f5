"""Proof reuse for reach-avoid: a grid over the start set of cells already proved, each with its steps to the goal.

A proved start box covers every float state in it: each one's trajectory stays safe and is in the goal (and the
joined invariant set) within its proved number of steps. So a reachable set at step k whose box lies inside the
union of proved cells with at most s steps each is done, in k + s steps. Only fully proved boxes enter the memo, so
no proof leans on itself. The grid's edges are the start set's own bisection midpoints, so a proved box covers
whole cells exactly and every lookup is a comparison of floats, never a rounding.
"""

from __future__ import annotations

import itertools

import numpy as np

MAX_CELLS = 1 << 20  # the memo's grid (a coarser one takes finer proved boxes as pieces of its cells)
MAX_REGION_CELLS = 1 << 18  # a memo over a region beyond the start set: rebuilt after every record, so smaller
GATHER = 64  # boxes meeting at most this many cells each are looked up cell by cell, else by prefix sums


def _edges(lo: float, hi: float, levels: int) -> np.ndarray:
    """The 2^levels + 1 edges of repeated bisection of [lo, hi], each midpoint computed as the splitter does."""
    e = np.array([lo, hi], dtype=np.float64)
    for _ in range(levels):
        mid = (e[:-1] + e[1:]) / 2
        out = np.empty(2 * len(e) - 1)
        out[0::2], out[1::2] = e, mid
        e = out
    return e


def region_edges(lo: float, hi: float, levels: int, below: int, above: int) -> np.ndarray:
    """The edges of 2^levels cells bisecting [lo, hi], extended by `below` and `above` cells of the same width."""
    e = _edges(lo, hi, levels)
    if len(e) < 2 or e[1] == e[0]:
        return e
    w = e[1] - e[0]
    return np.concatenate([lo - w * np.arange(below, 0, -1), e, hi + w * np.arange(1, above + 1)])


class ProofMemo:
    """Cells of the start box [lo, hi] proved so far: steps to the goal per cell, -1 where not proved. With
    `coarse` (per dim, exact edges of boxes such as region_edges'), the grid is those boxes bisected `levels` times
    each instead, so it may reach beyond the start box."""

    def __init__(self, lo, hi, levels, coarse=None):
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        levels = [int(v) if h > l else 0 for v, l, h in zip(levels, lo, hi)]
        if coarse is None:
            while np.prod([1 << v for v in levels]) > MAX_CELLS:
                levels[int(np.argmax(levels))] -= 1
            self.edges = [_edges(a, b, v) for a, b, v in zip(lo, hi, levels)]
        else:
            levels = [v if len(e) > 2 or e[1] > e[0] else 0 for v, e in zip(levels, coarse)]
            while np.prod([(len(e) - 1) << v for v, e in zip(levels, coarse)]) > MAX_REGION_CELLS and max(levels):
                levels[int(np.argmax(levels))] -= 1
            # each coarse box bisected as the splitter does, so its pieces are whole cells
            self.edges = [np.concatenate([e[:1]] + [_edges(a, b, v)[1:] for a, b in zip(e[:-1], e[1:])])
                          for e, v in zip(coarse, levels)]
        self.steps = np.full(tuple(len(e) - 1 for e in self.edges), -1, dtype=np.int32)
        self.part = np.zeros(self.steps.shape)  # the proved fraction of a cell, from boxes finer than the grid
        self.part_steps = np.zeros(self.steps.shape, dtype=np.int32)
        self._sum = None  # prefix sums of the proved cells, rebuilt at the first lookup after a record
        self.recorded = 0

    def _span(self, lo, hi):
        """Per dim: the first and last cell a box [lo, hi] meets (closed cells), -1 / n where it leaves the grid."""
        first = [np.searchsorted(e, lo[:, j], side="right") - 1 for j, e in enumerate(self.edges)]
        last = [np.searchsorted(e, hi[:, j], side="left") - 1 for j, e in enumerate(self.edges)]
        return first, last

    def record(self, lo, hi, steps: int) -> None:
        """A proved box; it must be one of the start set's bisection cells (else it is not recorded)."""
        lo, hi = np.atleast_2d(lo), np.atleast_2d(hi)
        idx = []
        exact = 1.0
        for j, e in enumerate(self.edges):
            a, b = float(lo[0, j]), float(hi[0, j])
            i, k = int(np.searchsorted(e, a)), int(np.searchsorted(e, b))
            if len(e) == 2 and a == b:  # a dim the start set does not extend in
                idx.append(slice(0, 1))
            elif i < len(e) and k < len(e) and e[i] == a and e[k] == b and k > i:
                idx.append(slice(i, k))  # whole cells
            else:  # finer than the grid in this dim: a bisection piece of one cell
                c = int(np.searchsorted(e, a, side="right")) - 1
                if not (0 <= c < len(e) - 1 and e[c] <= a < b <= e[c + 1]):
                    return
                level = int(np.rint(np.log2((e[c + 1] - e[c]) / (b - a))))
                sub = _edges(e[c], e[c + 1], level)  # the piece must be a cell of the cell's own bisection
                i = int(np.searchsorted(sub, a))
                if not (level > 0 and i + 1 < len(sub) and sub[i] == a and sub[i + 1] == b):
                    return
                idx.append(slice(c, c + 1))
                exact *= 2.0 ** -level
        cells = tuple(idx)
        self._sum = None
        self.recorded += 1
        if exact == 1.0:
            self.steps[cells] = np.maximum(self.steps[cells], steps)
            return
        self.part[cells] += exact
        self.part_steps[cells] = np.maximum(self.part_steps[cells], steps)
        # the pieces are distinct cells of one bisection tree, so disjoint: their dyadic volumes (exact sums) reach
        # the whole cell only once they cover it
        done = (self.part[cells] >= 1.0) & (self.steps[cells] < 0)
        self.steps[cells] = np.where(done, self.part_steps[cells], self.steps[cells])

    def covers(self, lo, hi, limit: int) -> tuple[np.ndarray, np.ndarray]:
        """Per box: True when every cell it meets is proved within `limit` steps, and the most steps they need."""
        n, d = lo.shape
        steps = np.zeros(n, dtype=np.int64)
        if not self.recorded or limit < 0 or not n:
            return np.zeros(n, dtype=bool), steps
        first, last = self._span(lo, hi)
        inside = np.ones(n, dtype=bool)
        for j in range(d):
            inside &= (first[j] >= 0) & (last[j] < self.steps.shape[j]) & (first[j] <= last[j])
        rows = np.flatnonzero(inside)
        if not len(rows):
            return inside, steps
        f = [np.asarray(v)[rows] for v in first]
        t = [np.asarray(v)[rows] + 1 for v in last]
        span = [int((t[j] - f[j]).max()) for j in range(d)]
        if np.prod(span) <= GATHER:
            # few cells per box: read them all (a cell past a box's span repeats its last one), no prefix sums
            at = []
            for j in range(d):
                o = np.arange(span[j]).reshape((1,) * (j + 1) + (-1,) + (1,) * (d - j - 1))
                at.append(f[j].reshape((-1,) + (1,) * d) + np.minimum(o, (t[j] - f[j] - 1).reshape((-1,) + (1,) * d)))
            cells = self.steps[tuple(at)].reshape(len(rows), -1)
            inside[rows] = cells.min(axis=1) >= 0
            steps[rows] = np.where(inside[rows], cells.max(axis=1), 0)
            return inside & (steps <= limit), steps
        if self._sum is None:
            ok = (self.steps >= 0).astype(np.int64)
            for j in range(d):
                ok = np.cumsum(ok, axis=j)
            self._sum = np.pad(ok, [(1, 0)] * d)
        total = np.zeros(len(rows), dtype=np.int64)
        for corner in itertools.product((0, 1), repeat=d):
            at = tuple(t[j] if c else f[j] for j, c in enumerate(corner))
            total += (-1) ** (d - sum(corner)) * self._sum[at]
        inside[rows] = total == np.prod([t[j] - f[j] for j in range(d)], axis=0)
        rows = np.flatnonzero(inside)
        steps[rows] = self.steps_over(lo[rows], hi[rows])
        return inside & (steps <= limit), steps

    def steps_over(self, lo, hi) -> np.ndarray:
        """Per box (covered ones): the most steps any cell it meets needs."""
        first, last = self._span(lo, hi)
        out = np.zeros(len(lo), dtype=np.int64)
        for i in range(len(lo)):
            out[i] = self.steps[tuple(slice(int(first[j][i]), int(last[j][i]) + 1)
                                      for j in range(lo.shape[1]))].max()
        return out
