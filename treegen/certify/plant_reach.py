"""Reach-avoid by interval reachability of the closed loop (a tree on an analytic plant), split by leaf.

Every start box is propagated step by step as boxes of states in outward-rounded interval arithmetic on the
plant's own equations. A box whose observations may reach leaves with different actions is cut (at the deciding
threshold when the feature reads one state, else through its widest side) up to `max_splits` times per step; what
stays mixed takes the hull of the actions. A start box is proved when every box of it is inside the goal (and the
joined invariant set) within the horizon, never leaving the safe set; failing that it is bisected, down to
`max_depth`, and a start box whose sampled trajectories break the claim is refuted.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from treegen.certify.arith import INTERVAL
from treegen.certify.interval import TWO_PI, Interval
from treegen.certify.plant_zonotope import propagate as propagate_zonotopes
from treegen.certify.tree_boxes import BoxTree


class Work:
    """A budget counted in work (box-steps, cells), never in seconds: the same spec gives the same answer under
    any machine load."""

    def __init__(self, limit: float = np.inf):
        self.limit, self.spent = limit, 0

    def spend(self, n: int) -> None:
        self.spent += int(n)

    @property
    def exhausted(self) -> bool:
        return self.spent >= self.limit


CHUNK = 256  # start boxes propagated together
REUSE_CHUNK = 128  # with proof reuse: fewer at once, so more of them find the boxes proved before them
REGION_CHUNK = 256  # with a reuse region: boxes at once, rounded up to a whole group of one step to the goal


@dataclass
class Boxes:
    """n boxes [lo, hi] (n, d) of states, each owned by one start box."""

    lo: np.ndarray
    hi: np.ndarray
    owner: np.ndarray

    def take(self, sel) -> "Boxes":
        return Boxes(self.lo[sel], self.hi[sel], self.owner[sel])

    @staticmethod
    def cat(parts: list["Boxes"]) -> "Boxes":
        return Boxes(np.vstack([p.lo for p in parts]), np.vstack([p.hi for p in parts]),
                     np.concatenate([p.owner for p in parts]))


@dataclass
class Closed:
    """The closed loop: plant equations and tree, both over boxes."""

    dyn: object  # plants.dynamics.Dynamics
    tree: BoxTree

    def observe(self, lo, hi):
        return self.dyn.observe(tuple(Interval(lo[:, j], hi[:, j]) for j in range(lo.shape[1])), INTERVAL)

    def actions(self, lo, hi):
        """Per box: the action interval (hull over the leaves it may reach) and the first mixed node (-1: none)."""
        obs = self.observe(lo, hi)
        reach, first = self.tree.route(obs)
        alo, ahi = np.full(len(lo), np.inf), np.full(len(lo), -np.inf)
        for j, leaf in enumerate(self.tree.leaf_ids):
            rows = reach[:, j]
            if not rows.any():
                continue
            u = self.tree.leaf_action(leaf, tuple(o[rows] for o in obs))
            if self.tree.discrete:
                u = self.tree.as_index(u)
            alo[rows] = np.minimum(alo[rows], np.broadcast_to(u.lo, (rows.sum(),)))
            ahi[rows] = np.maximum(ahi[rows], np.broadcast_to(u.hi, (rows.sum(),)))
        mixed = (first >= 0) & (alo < ahi)
        return alo, ahi, np.where(mixed, first, -1)

    def step(self, lo, hi, alo, ahi):
        out = self.dyn.step(tuple(Interval(lo[:, j], hi[:, j]) for j in range(lo.shape[1])), Interval(alo, ahi),
                            INTERVAL)
        n = len(lo)
        return (np.column_stack([np.broadcast_to(v.lo, (n,)) for v in out]),
                np.column_stack([np.broadcast_to(v.hi, (n,)) for v in out]))

    def float_run(self, x0: np.ndarray, steps: int) -> np.ndarray:
        """Float64 trajectories (n, steps + 1, d) of the closed loop from rows x0, as Gymnasium computes them."""
        X = np.array(x0, dtype=np.float64)
        out = [X]
        for k in range(steps):
            a = self.tree.float_action(self.dyn.float_observe(X))
            X = self.dyn.float_step(X, a) if k else _first_step(self.dyn, X, a)
            out.append(X)
        return np.stack(out, axis=1)


def _first_step(dyn, X, a):
    """reset() leaves a float64 state; a step stores Gymnasium's dtype (float32 for MountainCar)."""
    from treegen.plants.dynamics import FloatOps

    out = dyn.step(tuple(X[:, j] for j in range(X.shape[1])), np.asarray(a).reshape(-1), FloatOps(state_f32=False))
    return np.column_stack([np.broadcast_to(np.asarray(v, dtype=np.float64), (len(X),)) for v in out])


@dataclass
class SetBox:
    """A box of states with optional periodic angles: membership is modulo the period (the nearest copy)."""

    lo: np.ndarray
    hi: np.ndarray
    period: np.ndarray  # 0: not periodic

    def shift(self, lo, hi):
        """Boxes moved by whole periods so their midpoints are nearest this set's copy (outward rounded)."""
        if not np.any(self.period > 0):
            return lo, hi, None
        k = np.where(self.period > 0, np.rint(((lo + hi) / 2 - (self.lo + self.hi) / 2) /
                                              np.where(self.period > 0, self.period, 1.0)), 0.0)
        if not np.any(k):
            return lo, hi, k
        shift = Interval(k) * TWO_PI  # the only periodic plants here have period 2 pi
        return np.where(k != 0, (Interval(lo) - shift).lo, lo), np.where(k != 0, (Interval(hi) - shift).hi, hi), k

    def holds(self, lo, hi) -> np.ndarray:
        lo, hi, _ = self.shift(lo, hi)
        return np.all((lo >= self.lo) & (hi <= self.hi), axis=1)

    def meets(self, lo, hi) -> np.ndarray:
        lo, hi, _ = self.shift(lo, hi)
        return np.all((hi >= self.lo) & (lo <= self.hi), axis=1)

    def contains_points(self, X) -> np.ndarray:
        return self.holds(X, X)


@dataclass
class ReachOutcome:
    proved: list = field(default_factory=list)  # (lo, hi, steps) start boxes proved
    refuted: list = field(default_factory=list)  # (lo, hi, counterexample state, why)
    unknown: list = field(default_factory=list)  # (lo, hi, why)
    rounds: int = 0
    lemmas_proved: int = 0  # boxes beyond the start set proved for reuse (reach_avoid's region)
    boxes_propagated: int = 0
    max_steps: int = 0
    stopped: str = ""


def _split(lo, hi, dims, at):
    """Each box cut at `at` along dims: the left part [lo, at] and the right part [next float above at, hi]."""
    n = np.arange(len(lo))
    llo, lhi, rlo, rhi = lo.copy(), hi.copy(), lo.copy(), hi.copy()
    lhi[n, dims] = at
    rlo[n, dims] = np.nextafter(at, np.inf)
    return llo, lhi, rlo, rhi


def _cut(closed: Closed, lo, hi, node, scale):
    """Where to cut each mixed box: at the node's threshold when its feature reads one state (float32 of it),
    else the midpoint of its widest side (relative to scale)."""
    tree, dyn = closed.tree.tree, closed.dyn
    dims = np.argmax((hi - lo) / scale, axis=1)
    at = (lo[np.arange(len(lo)), dims] + hi[np.arange(len(lo)), dims]) / 2
    obs_state = dyn.obs_state
    for i, nid in enumerate(node):
        nd = tree.nodes[nid]
        f = tree.features[nd.feature]
        if len(f.terms) == 1 and not f.products and obs_state and obs_state[f.terms[0][0]] >= 0:
            j, c = obs_state[f.terms[0][0]], f.terms[0][1]
            b = closed.tree.bounds[nid]
            # c * float32(s) + bias <= b  <=>  s <= t (c > 0): cut just at the state value t, rounded in float32 terms
            t = (b - f.bias) / c
            if lo[i, j] < t < hi[i, j]:
                dims[i], at[i] = j, t
    return dims, at


def reach_avoid(closed: Closed, start: tuple, goal: SetBox, safe: SetBox, horizon: int, *, into=None,
                max_depth: int = 12, max_boxes: int = 64, max_splits: int = 4, work: Work | None = None,
                samples: int = 8, rng=None, max_width: float = 0.25, method: str = "box",
                generators: int = 8, reuse: bool = False, region: tuple | None = None) -> ReachOutcome:
    """Prove, refute or leave unknown each part of the start box (or list of boxes) by adaptive bisection; method
    "box" propagates interval boxes, "zonotope" zonotopes of centred-form steps (plant_zonotope.py).

    into: a callable (lo, hi) -> bool per box, the joined invariant set (a box must be inside it and the goal).
    reuse (zonotopes, with a goal): a set inside start boxes proved already is done (proof_memo.py); the start
    boxes then go in the order their centres' float trajectories reach the goal, nearest first. region (lo, hi),
    with reuse: boxes of the start boxes' size in it that float trajectories from the start set pass through are
    proved too (lemmas, counted in `lemmas_proved`, never in the fractions), so a set inside them is done."""
    rng = rng or np.random.default_rng(0)
    work = work or Work()
    starts = [start] if not isinstance(start, list) else start
    scale = np.maximum(np.minimum(safe.hi - safe.lo, np.array(closed.dyn.state_high) - closed.dyn.state_low),
                       1e-12)
    scale = np.where(safe.period > 0, np.minimum(scale, safe.period), scale)
    out = ReachOutcome()
    # (lo, hi, depth, lemma, the step the centre's float trajectory reaches the goal)
    queue = [(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64), 0, False, 0) for a, b in starts]
    memo = None
    if reuse and method == "zonotope" and goal is not None:
        memo, queue = _memo_and_order(closed, queue, goal, safe, horizon, into, max_depth, region, rng)
    chunk = CHUNK if memo is None else REUSE_CHUNK
    while queue:
        if work.exhausted:
            out.unknown += [(q[0], q[1], "work budget") for q in queue if not q[3]]
            out.stopped = "work budget"
            break
        # CHUNK start boxes at a time, their halves queued behind: a budget that runs out leaves the rest unknown
        # instead of every box still in flight. With a region, whole groups of boxes whose centres reach the goal at
        # one step, REGION_CHUNK at least: a box leans on ones nearer the goal, proved early in the same run
        n = min(chunk, len(queue))
        if region is not None:
            n = min(REGION_CHUNK, len(queue))
            while n < len(queue) and queue[n][4] == queue[n - 1][4]:
                n += 1
        pending, queue = queue[:n], queue[n:]
        out.rounds += 1
        if method == "zonotope":
            lemma = {id(p[0]): p[3] for p in pending}
            found = ReachOutcome()
            failed = propagate_zonotopes(closed, pending, goal, safe, horizon, into, max_boxes, max_splits, scale,
                                         found, work, max_width, generators, memo)
            out.boxes_propagated += found.boxes_propagated
            for b in found.proved:
                if lemma[id(b[0])]:
                    out.lemmas_proved += 1
                else:
                    out.proved.append(b)
                    out.max_steps = max(out.max_steps, b[2])
        else:
            failed = _propagate(closed, pending, goal, safe, horizon, into, max_boxes, max_splits, scale, out, work,
                                max_width)
        nxt = []
        bad = [(p, why) for p, why in zip(pending, failed) if why is not None]
        # a lemma is no claim: it is only bisected, never searched for a counterexample
        cexs = iter(_sample_violations(closed, [p for p, _ in bad if not p[3]], goal, safe, horizon, into, samples,
                                       rng))
        for (lo, hi, depth, is_lemma, reach), why in bad:
            cex = None if is_lemma else next(cexs)
            if cex is not None:
                out.refuted.append((lo, hi, cex[0], cex[1]))
                continue
            width = (hi - lo) / scale
            if depth >= max_depth or not np.any(width > 0):
                if not is_lemma:
                    out.unknown.append((lo, hi, why))
                continue
            j = int(np.argmax(width))
            mid = (lo[j] + hi[j]) / 2
            a_hi, b_lo = hi.copy(), lo.copy()
            a_hi[j], b_lo[j] = mid, mid
            nxt += [(lo, a_hi, depth + 1, is_lemma, reach), (b_lo, hi, depth + 1, is_lemma, reach)]
        queue += nxt
    return out


def _memo_and_order(closed, queue, goal, safe, horizon, into, max_depth, region=None, rng=None):
    """The proof memo over the start boxes' hull (cells as fine as max_depth more bisections of the smallest start
    box), and the start boxes sorted by the step their centre's float trajectory reaches the goal (never: last).
    With a region, the memo spans it and the lemma boxes join the queue (_lemmas)."""
    from treegen.certify.proof_memo import ProofMemo, region_edges

    lo = np.min([q[0] for q in queue], axis=0)
    hi = np.max([q[1] for q in queue], axis=0)
    small = np.min([q[1] - q[0] for q in queue], axis=0)
    steps = np.where(small > 0, np.rint(np.log2(np.where(small > 0, (hi - lo) / np.where(small > 0, small, 1), 1))),
                     0).astype(int)
    levels = steps + max_depth
    if region is None:
        memo = ProofMemo(lo, hi, levels)
    else:
        coarse = []
        for j in range(len(lo)):
            w = (hi[j] - lo[j]) / 2.0 ** steps[j] if hi[j] > lo[j] else 0.0
            below = int(np.ceil((lo[j] - region[0][j]) / w)) if w > 0 else 0
            above = int(np.ceil((region[1][j] - hi[j]) / w)) if w > 0 else 0
            coarse.append(region_edges(lo[j], hi[j], int(steps[j]), max(below, 0), max(above, 0)))
        memo = ProofMemo(lo, hi, [max_depth] * len(lo), coarse)
        queue = queue + _lemmas(closed, queue, coarse, goal, safe, horizon, into, rng)
    centres = np.array([(q[0] + q[1]) / 2 for q in queue])
    _, reached, _ = check_trajectories(closed, centres, goal, safe, horizon, into)
    reached = np.where(reached >= 0, reached, horizon + 1)
    order = np.argsort(reached, kind="stable")
    return memo, [queue[i][:4] + (int(reached[i]),) for i in order]


LEMMA_SAMPLES = 4  # float trajectories per start box that pick the lemma boxes


def _lemmas(closed, queue, coarse, goal, safe, horizon, into, rng):
    """The boxes of the coarse grid (outside the start boxes) that float trajectories from random states of each
    start box pass through before the goal, with their neighbours (a set spreads around its centre's path)."""
    X = np.vstack([rng.uniform(q[0], q[1], size=(LEMMA_SAMPLES, len(q[0]))) for q in queue])
    shape = tuple(max(len(e) - 1, 1) for e in coarse)
    seen = np.zeros(shape, dtype=bool)
    for k in range(horizon + 1):
        inside = goal.contains_points(X)
        if into is not None and inside.any():
            inside &= into(X, X)
        X = X[~inside & safe.contains_points(X)]
        if not len(X):
            break
        idx = tuple(np.clip(np.searchsorted(e, X[:, j], side="right") - 1, 0, n - 1)
                    for j, (e, n) in enumerate(zip(coarse, shape)))
        onto = np.all([(X[:, j] >= e[0]) & (X[:, j] <= e[-1]) for j, e in enumerate(coarse)], axis=0)
        seen[tuple(i[onto] for i in idx)] = True
        if k == horizon:
            break
        a = closed.tree.float_action(closed.dyn.float_observe(X))
        X = closed.dyn.float_step(X, a) if k else _first_step(closed.dyn, X, a)
    ring = seen.copy()
    for j in range(seen.ndim):
        if shape[j] > 1:
            lo_side = [slice(None)] * seen.ndim
            hi_side = [slice(None)] * seen.ndim
            lo_side[j], hi_side[j] = slice(1, None), slice(None, -1)
            ring[tuple(lo_side)] |= seen[tuple(hi_side)]
            ring[tuple(hi_side)] |= seen[tuple(lo_side)]
    starts = {tuple(np.concatenate([q[0], q[1]])) for q in queue}
    out = []
    for cell in np.argwhere(ring):
        lo = np.array([e[i] for e, i in zip(coarse, cell)])
        hi = np.array([e[i + 1] for e, i in zip(coarse, cell)])
        if tuple(np.concatenate([lo, hi])) not in starts:
            out.append((lo, hi, 0, True, 0))
    return out


def _propagate(closed, pending, goal, safe, horizon, into, max_boxes, max_splits, scale, out, work: Work,
               max_width=0.25):
    """Propagate every pending start box at once; per start box None (proved, recorded) or why it failed."""
    m = len(pending)
    why: list = [None] * m
    alive = np.ones(m, dtype=bool)
    B = Boxes(np.array([p[0] for p in pending]), np.array([p[1] for p in pending]), np.arange(m))
    for k in range(horizon + 1):
        if work.exhausted:
            for o in np.flatnonzero(alive):
                why[o] = "work budget"
            return why
        done = goal.holds(B.lo, B.hi) if goal is not None else np.zeros(len(B.owner), dtype=bool)
        if into is not None and done.any():
            done &= into(B.lo, B.hi)
        unsafe = ~safe.holds(B.lo, B.hi)
        for o in np.unique(B.owner[unsafe & ~done]):
            if alive[o]:
                alive[o] = False
                why[o] = f"a box may leave the safe set at step {k}"
        B = B.take(~done & alive[B.owner])
        gone = np.setdiff1d(np.flatnonzero(alive), np.unique(B.owner))
        for o in gone:
            alive[o] = False
            out.proved.append((pending[o][0], pending[o][1], k))
            out.max_steps = max(out.max_steps, k)
        if not len(B.owner):
            return why
        if k == horizon:
            if goal is None:  # safety only: surviving the horizon inside the safe set is the claim
                for o in np.flatnonzero(alive):
                    alive[o] = False
                    out.proved.append((pending[o][0], pending[o][1], k))
                    out.max_steps = max(out.max_steps, k)
            break
        # cut boxes whose leaves disagree, up to max_splits times
        alo, ahi, node = closed.actions(B.lo, B.hi)
        for _ in range(max_splits):
            mixed = node >= 0
            if not mixed.any():
                break
            M = B.take(mixed)
            dims, at = _cut(closed, M.lo, M.hi, node[mixed], scale)
            llo, lhi, rlo, rhi = _split(M.lo, M.hi, dims, at)
            keep = B.take(~mixed)
            B = Boxes.cat([keep, Boxes(llo, lhi, M.owner), Boxes(rlo, rhi, M.owner)])
            B = B.take(np.all(B.lo <= B.hi, axis=1))
            alo, ahi, node = closed.actions(B.lo, B.hi)
        B, alo, ahi = _merge_crowded(B, alo, ahi, m, max_boxes)
        out.boxes_propagated += len(B.owner)
        work.spend(len(B.owner))
        with np.errstate(all="ignore"):
            try:
                nlo, nhi = closed.step(B.lo, B.hi, alo, ahi)
            except ArithmeticError:
                nlo, nhi = np.full_like(B.lo, -np.inf), np.full_like(B.hi, np.inf)
        bad = ~(np.isfinite(nlo).all(axis=1) & np.isfinite(nhi).all(axis=1))
        wide = ~bad & np.any((nhi - nlo) > max_width * scale, axis=1)
        for o in np.unique(B.owner[wide]):
            if alive[o]:
                alive[o] = False
                why[o] = f"a box wider than {max_width:g} of the safe set at step {k + 1}"
        for o in np.unique(B.owner[bad]):
            if alive[o]:
                alive[o] = False
                why[o] = f"the enclosure fails at step {k + 1}"
        B = Boxes(nlo, nhi, B.owner).take(~bad & alive[B.owner])
    for o in np.flatnonzero(alive):
        if why[o] is None:
            why[o] = f"not every box is in the goal within {horizon} steps"
    return why


def _merge_crowded(B: Boxes, alo, ahi, m: int, max_boxes: int):
    """A start box with more than max_boxes boxes has them replaced by their hull (with the hull of their actions):
    sound, and what keeps chattering leaves from doubling the boxes at every step."""
    counts = np.bincount(B.owner, minlength=m)
    crowded = counts > max_boxes
    if not crowded.any():
        return B, alo, ahi
    rows = crowded[B.owner]
    owners = np.flatnonzero(crowded)
    lo = np.array([B.lo[B.owner == o].min(axis=0) for o in owners])
    hi = np.array([B.hi[B.owner == o].max(axis=0) for o in owners])
    a_lo = np.array([alo[B.owner == o].min() for o in owners])
    a_hi = np.array([ahi[B.owner == o].max() for o in owners])
    keep = ~rows
    return (Boxes.cat([B.take(keep), Boxes(lo, hi, owners)]), np.concatenate([alo[keep], a_lo]),
            np.concatenate([ahi[keep], a_hi]))


def check_trajectories(closed: Closed, X0, goal: SetBox, safe: SetBox, horizon: int, into=None):
    """Float trajectories from rows X0: per row (ok, first step in the goal or -1, first unsafe step or -1).
    A row stops at its first step in the goal (and the joined set) or out of the safe set."""
    X = np.array(X0, dtype=np.float64)
    n = len(X)
    reached, unsafe = np.full(n, -1), np.full(n, -1)
    live = np.arange(n)
    for k in range(horizon + 1):
        inside = goal.contains_points(X) if goal is not None else np.full(len(X), k == horizon)
        if into is not None and inside.any():
            inside &= into(X, X)
        bad = ~safe.contains_points(X) & ~(inside & (goal is not None))
        unsafe[live[bad]] = k
        reached[live[inside]] = k
        keep = ~(inside | bad)
        X, live = X[keep], live[keep]
        if not len(live) or k == horizon:
            break
        a = closed.tree.float_action(closed.dyn.float_observe(X))
        X = closed.dyn.float_step(X, a) if k else _first_step(closed.dyn, X, a)
    return (reached >= 0) & (unsafe < 0), reached, unsafe


def _sample_violations(closed, boxes, goal, safe, horizon, into, samples, rng):
    """Per start box [lo, hi]: a start state (corners, centre, random) whose float trajectory breaks the claim and
    why, or None; all boxes' samples run as one batch."""
    if not boxes:
        return []
    X0 = np.vstack([np.vstack([lo, hi, (lo + hi) / 2, rng.uniform(lo, hi, size=(max(samples - 3, 0), len(lo)))])
                    for lo, hi, *_ in boxes])
    ok, reached, unsafe = check_trajectories(closed, X0, goal, safe, horizon, into)
    per = len(X0) // len(boxes)
    out = []
    for b in range(len(boxes)):
        rows = np.arange(b * per, (b + 1) * per)
        badrows = rows[~ok[rows]]
        if not len(badrows):
            out.append(None)
            continue
        i = int(badrows[0])
        why = (f"leaves the safe set at step {unsafe[i]}" if unsafe[i] >= 0 else
               f"not in the goal{' and the invariant set' if into is not None else ''} within {horizon} steps")
        out.append((X0[i], why))
    return out
