"""Zonotope reachability of a tree's closed loop on an analytic plant: a reachable-set tree of centred-form steps.

Each reachable set is a zonotope c + G e (e in [-1, 1]^m) with its interval box. A step evaluates the plant's own
float code as a centred form over the box (treegen.certify.centred: slopes plus every rounding's bound), so
f(x) in f(c) + D (x - c); with x - c = G e the image is the zonotope mid(D) G e plus a box holding f(c), rad(D) |G|
and the matrix product's rounding. That box joins as new generators, and Girard's reduction keeps m bounded. A set
whose leaves disagree is bisected along the generator that crosses the deciding feature most (`max_splits` times a
step), and a set grown wider than `max_width` is bisected along its widest generator: the reachable-set tree.
Where leaves still disagree, see _actions.
"""

from __future__ import annotations

import numpy as np

from treegen.certify.centred import CF, CentredOps, Undecided
from treegen.certify.interval import Interval

_REL = 1e-12  # relative slack on sums of non-negative float terms (their rounding is below 1e-14 relative)
_ABS = 1e-300
JUMP = 0.02


def _up(x):
    return np.nextafter(x * (1 + _REL) + _ABS, np.inf)


class Zonos:
    """n zonotopes c (n, d) + G (n, d, m) e, each with a box [lo, hi] holding it, owned by start boxes."""

    def __init__(self, c, G, lo, hi, owner):
        self.c, self.G, self.lo, self.hi, self.owner = c, G, lo, hi, owner

    @staticmethod
    def of_boxes(lo, hi, owner, m: int) -> "Zonos":
        n, d = lo.shape
        c = (lo + hi) / 2
        G = np.zeros((n, d, m))
        G[:, np.arange(d), np.arange(d)] = _up(np.maximum(hi - c, c - lo))
        return Zonos(c, G, lo.copy(), hi.copy(), owner)

    def take(self, sel) -> "Zonos":
        return Zonos(self.c[sel], self.G[sel], self.lo[sel], self.hi[sel], self.owner[sel])

    @staticmethod
    def cat(parts: list["Zonos"]) -> "Zonos":
        return Zonos(*(np.concatenate([getattr(p, k) for p in parts]) for k in ("c", "G", "lo", "hi", "owner")))

    def __len__(self):
        return len(self.owner)


def _states(Z: Zonos, ops: CentredOps):
    """The state as centred forms over each box, expanded at the zonotope's centre (inside its box)."""
    n, d = Z.c.shape
    out = []
    for j in range(d):
        unit = np.zeros((d, n))
        unit[j] = 1.0
        out.append(CF(Interval(Z.c[:, j]), Interval(unit), Interval(Z.lo[:, j], Z.hi[:, j])))
    return tuple(out)


def _over_zonotope(f: CF, G) -> tuple[np.ndarray, np.ndarray]:
    """The range of a centred form over the zonotope (f.m + f.d . G e), within its range over the box."""
    mid = (f.d.lo + f.d.hi) / 2  # (vars, n)
    rad = _up(np.maximum(f.d.hi - mid, mid - f.d.lo))
    a = np.einsum("vn,nvk->nk", mid, G)
    r = _up(np.abs(a).sum(axis=1) + _up(np.einsum("vn,nvk->n", rad, np.abs(G))))
    r = _up(r + _up(G.shape[1] * 2.0 ** -52 * np.einsum("vn,nvk->n", np.abs(mid), np.abs(G))))
    lo, hi = np.nextafter(f.m.lo - r, -np.inf), np.nextafter(f.m.hi + r, np.inf)
    lo, hi = np.broadcast_to(lo, r.shape), np.broadcast_to(hi, r.shape)
    return np.maximum(lo, np.broadcast_to(f.v.lo, r.shape)), np.minimum(hi, np.broadcast_to(f.v.hi, r.shape))


def _features(tree, obs, G, ops):
    """Every split feature's centred form, its range over each zonotope, and its value as BoxTree.feature gave it."""
    forms, ranges, raw = {}, {}, {}
    for k in {nd.feature for nd in tree.tree.nodes if not nd.is_leaf}:
        raw[k] = tree.feature(k, obs)
        f = ops.const(raw[k])
        forms[k], ranges[k] = f, _over_zonotope(f, G)
    return forms, ranges, raw


def _split_along(Z: Zonos, sel: np.ndarray, k: np.ndarray) -> Zonos:
    """The zonotopes `sel` bisected along generator k[row]: c -+ g/2 with g/2 (exact), the centre's rounding
    joined as a box."""
    S = Z.take(sel)
    k = k[sel]
    rows = np.arange(len(S))
    g = S.G[rows, :, k] / 2
    G = S.G.copy()
    G[rows, :, k] = g
    parts = []
    for sign in (-1.0, 1.0):
        c = S.c + sign * g
        err = _up(2.0 ** -52 * np.abs(c))
        Gs = _add_box(G, err)
        parts.append(_bounded(Zonos(c, Gs, S.lo, S.hi, S.owner)))
    return Zonos.cat([Z.take(~sel)] + parts)


def _add_box(G, r):
    """G with the box of radius r (n, d) joined as generators, reduced back to G's count (Girard)."""
    n, d, m = G.shape
    full = np.concatenate([G, np.zeros((n, d, d))], axis=2)
    full[:, np.arange(d), m + np.arange(d)] = r
    return _reduce(full, m)


def _reduce(G, m: int):
    """Keep the m - d generators least like a box; the rest are enclosed by their interval hull (d generators)."""
    n, d, total = G.shape
    if total <= m:
        return G
    score = np.abs(G).sum(axis=1) - np.abs(G).max(axis=1)  # (n, total)
    order = np.argsort(-score, axis=1, kind="stable")
    keep, rest = order[:, : m - d], order[:, m - d:]
    rows = np.arange(n)[:, None]
    Gk = G.transpose(0, 2, 1)[rows, keep].transpose(0, 2, 1)
    box = _up(np.abs(G.transpose(0, 2, 1)[rows, rest]).sum(axis=1))  # (n, d)
    out = np.concatenate([Gk, np.zeros((n, d, d))], axis=2)
    out[:, np.arange(d), m - d + np.arange(d)] = box
    return out


def _bounded(Z: Zonos) -> Zonos:
    """The box: the zonotope's interval hull within the old box, widened to hold the centre."""
    r = _up(np.abs(Z.G).sum(axis=2))
    lo = np.maximum(np.nextafter(Z.c - r, -np.inf), Z.lo)
    hi = np.minimum(np.nextafter(Z.c + r, np.inf), Z.hi)
    return Zonos(Z.c, Z.G, np.minimum(lo, Z.c), np.maximum(hi, Z.c), Z.owner)


def _leaf_forms(closed, obs, ops, known: dict | None = None) -> list:
    tree, out = closed.tree, []
    for leaf in tree.leaf_ids:
        a = tree.leaf_action(leaf, obs, known)
        if tree.discrete:
            if isinstance(a, CF):
                raise Undecided("an affine leaf on a discrete plant")
            a = tree.as_index(a)
        out.append(ops.const(a))
    return out


def _actions(forms: list, reach, G, ops, jump_limit: float):
    """Per zonotope: the action's centred form and which rows must be followed once per leaf instead. One leaf:
    its law. Several: the first one's law plus the interval E holding every other's difference to it over the set
    (an input the centre term absorbs); a set whose E is wider than jump_limit (a discontinuous tree) is branched."""
    n = reach.shape[0]
    ref = np.argmax(reach, axis=1)
    u = forms[0]
    for j in range(1, len(forms)):
        u = forms[j].where(ref == j, u)
    elo, ehi = np.zeros(n), np.zeros(n)
    for j in range(len(forms)):
        rows = reach[:, j] & (ref != j)
        if not rows.any():
            continue
        lo, hi = _over_zonotope(forms[j] - u, G)
        elo, ehi = np.where(rows, np.minimum(elo, lo), elo), np.where(rows, np.maximum(ehi, hi), ehi)
    branch = (ehi - elo) > jump_limit
    return u + ops.const(Interval(np.where(branch, 0.0, elo), np.where(branch, 0.0, ehi))), branch


def successors(closed, Z: Zonos, m: int, max_splits: int, scale, jump_limit: float = np.inf) -> tuple:
    """Every zonotope's image, split by leaf first; (images, failed rows of the images: the form did not hold).
    A set still mixed after max_splits bisections takes one leaf's law plus the others' difference to it
    (_actions), or, where that difference is wider than jump_limit, is followed once per leaf."""
    d = Z.c.shape[1]
    for rnd in range(max_splits + 1):
        ops = CentredOps(d, len(Z))
        states = _states(Z, ops)
        obs = closed.dyn.observe(states, ops)
        forms, ranges, raw = _features(closed.tree, obs, Z.G, ops)
        reach, first = closed.tree.route(obs, ranges)
        try:
            u, branch = _actions(_leaf_forms(closed, obs, ops, raw), reach, Z.G, ops, jump_limit)
        except (Undecided, ArithmeticError):
            return Z, np.ones(len(Z), dtype=bool)
        mixed = branch & (first >= 0)
        if not mixed.any() or rnd == max_splits:
            break
        # only a set the action jumps across is bisected: along the generator crossing the deciding feature most
        k = np.zeros(len(Z), dtype=np.int64)
        for i in np.flatnonzero(mixed):
            f = forms[closed.tree.tree.nodes[first[i]].feature]
            slope = (f.d.lo[:, i] + f.d.hi[:, i]) / 2
            k[i] = int(np.argmax(np.abs(slope @ Z.G[i])))
        Z = _split_along(Z, mixed, k)
    try:  # u, branch: the last round's, over the sets as they are now
        if branch.any():  # followed once per leaf: its image is inside the union of the leaves' images
            keep = ~branch
            rows, leaves = np.nonzero(reach & branch[:, None])
            Zb = Z.take(rows)
            one = np.zeros((len(rows), reach.shape[1]), dtype=bool)
            one[np.arange(len(rows)), leaves] = True
            opb = CentredOps(d, len(Zb))
            sb = _states(Zb, opb)
            ub, _ = _actions(_leaf_forms(closed, closed.dyn.observe(sb, opb), opb), one, Zb.G, opb, np.inf)
            Zk, bk = _image(Z.take(keep), [ops.const(v)[keep] for v in closed.dyn.step(states, u, ops)], m)
            Zb, bb = _image(Zb, [opb.const(v) for v in closed.dyn.step(sb, ub, opb)], m)
            return Zonos.cat([Zk, Zb]), np.concatenate([bk, bb])
        y = closed.dyn.step(states, u, ops)
    except (Undecided, ArithmeticError):
        return Z, np.ones(len(Z), dtype=bool)
    return _image(Z, [ops.const(v) for v in y], m)


def _image(Z: Zonos, y: list, m: int) -> tuple[Zonos, np.ndarray]:
    n, d = Z.c.shape
    mlo = np.column_stack([np.broadcast_to(v.m.lo, (n,)) for v in y])
    mhi = np.column_stack([np.broadcast_to(v.m.hi, (n,)) for v in y])
    Dlo = np.stack([np.broadcast_to(v.d.lo, (d, n)) for v in y]).transpose(2, 0, 1)  # (n, out, vars)
    Dhi = np.stack([np.broadcast_to(v.d.hi, (d, n)) for v in y]).transpose(2, 0, 1)
    vlo = np.column_stack([np.broadcast_to(v.v.lo, (n,)) for v in y])
    vhi = np.column_stack([np.broadcast_to(v.v.hi, (n,)) for v in y])
    bad = ~(np.isfinite(mlo).all(1) & np.isfinite(mhi).all(1) & np.isfinite(Dlo).all((1, 2)) &
            np.isfinite(Dhi).all((1, 2)) & np.isfinite(vlo).all(1) & np.isfinite(vhi).all(1))
    with np.errstate(all="ignore"):
        c = (mlo + mhi) / 2
        rm = _up(np.maximum(mhi - c, c - mlo))
        Dm = (Dlo + Dhi) / 2
        Dr = _up(np.maximum(Dhi - Dm, Dm - Dlo))
        G = np.einsum("nov,nvk->nok", Dm, Z.G)
        absG = np.abs(Z.G).sum(axis=2)  # (n, vars)
        err = _up(Z.G.shape[2] * d * 2.0 ** -52 * np.einsum("nov,nv->no", np.abs(Dm), absG))
        r = _up(rm + _up(np.einsum("nov,nv->no", Dr, absG)) + err)
        G = _add_box(G, r)
        out = _bounded(Zonos(c, G, vlo, vhi, Z.owner))
    bad |= ~(np.isfinite(out.lo).all(1) & np.isfinite(out.hi).all(1))
    return out, bad


def widest_generator(Z: Zonos, scale) -> np.ndarray:
    return np.argmax(np.abs(Z.G / scale[None, :, None]).max(axis=1), axis=1)


def split_wide(Z: Zonos, wide: np.ndarray, scale) -> Zonos:
    return _split_along(Z, wide, widest_generator(Z, scale)) if wide.any() else Z


def propagate(closed, pending, goal, safe, horizon, into, max_boxes, max_splits, scale, out, work,
              max_width=0.25, generators: int = 8, memo=None):
    """plant_reach._propagate over zonotopes: per start box None (proved, recorded) or why it failed. memo: the
    cells proved so far (proof_memo.ProofMemo); a set inside them is done, and each box proved here joins them."""
    m = len(pending)
    why: list = [None] * m
    need = np.zeros(m, dtype=np.int64)  # per start box: the steps its sets need to the goal so far
    alive = np.ones(m, dtype=bool)
    d = len(pending[0][0])
    t = closed.tree
    # a jump of the action wider than this across a split is followed leaf by leaf (JUMP of the action range)
    jump_limit = 0.5 if t.discrete else JUMP * (t.tree.action_high - t.tree.action_low)
    Z = Zonos.of_boxes(np.array([p[0] for p in pending]), np.array([p[1] for p in pending]), np.arange(m),
                       max(generators, 2 * d))
    for k in range(horizon + 1):
        if work.exhausted:
            for o in np.flatnonzero(alive):
                why[o] = "work budget"
            return why
        done = goal.holds(Z.lo, Z.hi) if goal is not None else np.zeros(len(Z), dtype=bool)
        if into is not None and done.any():
            done &= into(Z.lo, Z.hi)
        np.maximum.at(need, Z.owner[done], k)
        if memo is not None and goal is not None:
            reused, steps = memo.covers(Z.lo, Z.hi, horizon - k)
            reused &= ~done
            if reused.any():
                np.maximum.at(need, Z.owner[reused], k + steps[reused])
                done |= reused
        unsafe = ~safe.holds(Z.lo, Z.hi)
        for o in np.unique(Z.owner[unsafe & ~done]):
            if alive[o]:
                alive[o], why[o] = False, f"a set may leave the safe set at step {k}"
        Z = Z.take(~done & alive[Z.owner])
        for o in np.setdiff1d(np.flatnonzero(alive), np.unique(Z.owner)):
            alive[o] = False
            out.proved.append((pending[o][0], pending[o][1], int(need[o])))
            out.max_steps = max(out.max_steps, int(need[o]))
            if memo is not None:
                memo.record(pending[o][0], pending[o][1], int(need[o]))
        if not len(Z):
            return why
        if k == horizon:
            if goal is None:
                for o in np.flatnonzero(alive):
                    alive[o] = False
                    out.proved.append((pending[o][0], pending[o][1], k))
                    out.max_steps = max(out.max_steps, k)
            break
        # the reachable-set tree: a set grown wider than max_width of the safe set is bisected
        for _ in range(4):
            wide = np.any((Z.hi - Z.lo) > max_width * scale, axis=1)
            if not wide.any():
                break
            Z = split_wide(Z, wide, scale)
        counts = np.bincount(Z.owner, minlength=m)
        for o in np.flatnonzero((counts > max_boxes) & alive):
            alive[o], why[o] = False, f"more than {max_boxes} sets at step {k}"
        Z = Z.take(alive[Z.owner])
        if not len(Z):
            break
        Z, bad = successors(closed, Z, Z.G.shape[2], max_splits, scale, jump_limit)
        out.boxes_propagated += len(Z)
        work.spend(len(Z))
        for o in np.unique(Z.owner[bad]):
            if alive[o]:
                alive[o], why[o] = False, f"the enclosure fails at step {k + 1}"
        Z = Z.take(~bad & alive[Z.owner])
    for o in np.flatnonzero(alive):
        if why[o] is None:
            why[o] = f"not every set is in the goal within {horizon} steps"
    return why
