"""A tree file as Z3 constraints over a box of inputs, in three precisions.

relaxed  (the one that proves): inputs are reals in the box, each may also be NaN or +-inf when the box allows it;
         a split  float32(v) <= t  becomes  v <= float32_le_bound(t)  (proved per node by prove_split_rewrites);
         a derived feature's float64 value is a fresh real within the proven rounding interval of its exact value
         (rounding.feature_error_bound), shared by every node and tree that computes the same feature.
         Every float64 execution is a model of it, so UNSAT proves the property for the implementation.
tight    (a heuristic that finds witnesses): the same paths shrunk inwards by more than any rounding, so a model's
         inputs, rounded to float64, almost always follow the path; nothing is concluded before a replay.
exact    (FPDomain, the last word on one path): float64 inputs and the feature arithmetic in Z3's floating-point theory.
naive    (only to show what goes wrong): real arithmetic, v <= t, no casts, no rounding; unsound.
"""

from __future__ import annotations

import copy
import math
import struct
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import z3

from treegen.tree import Feature, Tree, float32_le_bound
from treegen.verification.query import run_query
from treegen.verification.rounding import (DBL_MAX, UNIT_ROUNDOFF, ErrorBound, feature_error_bound, next_up,
                                           rational, to_float64)

MODES = ("relaxed", "tight", "naive")
_TIGHT_FLOOR = Fraction(1, 2**1060)  # keeps a shrunk path away from the threshold even where the error bound is ~0


# --- constant folding for Boolean flags: Python bools where a condition is decided, Z3 terms where it is not ----
def conj(*xs):
    terms = []
    for x in xs:
        if x is False:
            return False
        if x is not True:
            terms.append(x)
    return True if not terms else terms[0] if len(terms) == 1 else z3.And(terms)


def disj(*xs):
    terms = []
    for x in xs:
        if x is True:
            return True
        if x is not False:
            terms.append(x)
    return False if not terms else terms[0] if len(terms) == 1 else z3.Or(terms)


def neg(x):
    return (not x) if isinstance(x, bool) else z3.Not(x)


def as_z3(x, ctx):
    """A folded flag as a Z3 Boolean term."""
    return z3.BoolVal(x, ctx) if isinstance(x, bool) else x


def q(value, ctx) -> z3.ArithRef:
    """An exact rational constant."""
    return z3.RealVal(Fraction(value), ctx)


@dataclass
class FeatureTerm:
    """One float64 feature in a query: its value term, its class flags and the exact real it approximates."""

    value: z3.ArithRef  # the float64 value when finite (a fresh real in relaxed mode, unless the feature is exact)
    linear: z3.ArithRef  # bias + sum c x over the reals
    error: z3.ArithRef | None  # the rounding bound at this x (None when exact)
    magnitude: z3.ArithRef  # |bias| + sum |c||x|
    bound: ErrorBound
    nan: object = False
    pinf: object = False
    ninf: object = False

    @property
    def finite(self):
        return conj(neg(self.nan), neg(self.pinf), neg(self.ninf))


class Box:
    """Closed bounds per input (an input not named ranges over every finite float64), optionally NaN and +-inf."""

    def __init__(self, bounds: dict[str, tuple[float, float]] | None = None, nonfinite: bool = False):
        self.bounds = dict(bounds or {})
        self.nonfinite = bool(nonfinite)

    def interval(self, name: str) -> tuple[float, float]:
        return self.bounds.get(name, (-float(DBL_MAX), float(DBL_MAX)))

    def to_dict(self) -> dict:
        return {"bounds": {k: list(v) for k, v in self.bounds.items()}, "nonfinite": self.nonfinite}


class Domain:
    """The input variables of one query over one box, and the feature terms built on them (shared by name-free key)."""

    def __init__(self, ctx: z3.Context, inputs, box: Box, mode: str = "relaxed"):
        if mode not in MODES:
            raise ValueError(f"mode {mode!r}")
        self.ctx, self.inputs, self.box, self.mode = ctx, tuple(inputs), box, mode
        self.x, self.nan, self.pinf, self.ninf, self.lo, self.hi = [], [], [], [], [], []
        self.constraints = []
        self._names = set(self.inputs)
        for name in self.inputs:
            lo, hi = box.interval(name)
            x = z3.Real(name, ctx)
            self.x.append(x)
            self.lo.append(lo)
            self.hi.append(hi)
            self.constraints += [q(lo, ctx) <= x, x <= q(hi, ctx)]
            if box.nonfinite and mode != "naive":
                flags = [z3.Bool(self.fresh(f"{name}_is_{k}"), ctx) for k in ("nan", "pinf", "ninf")]
                self.constraints += _at_most_one(flags)
            else:
                flags = [False, False, False]
            self.nan.append(flags[0])
            self.pinf.append(flags[1])
            self.ninf.append(flags[2])
        self._features: dict = {}

    def fresh(self, name: str) -> str:
        """A variable name no input and no other variable of this domain has (a clash would merge two variables)."""
        while name in self._names:
            name += "_"
        self._names.add(name)
        return name

    # --- features ---------------------------------------------------------------------------
    def abs_x(self, i: int) -> z3.ArithRef:
        if self.lo[i] >= 0:
            return self.x[i]
        if self.hi[i] <= 0:
            return -self.x[i]
        return z3.If(self.x[i] >= 0, self.x[i], -self.x[i])

    def max_magnitude(self, feature: Feature) -> Fraction:
        """The largest |bias| + sum |c||x| over the box."""
        return abs(rational(feature.bias)) + sum(
            (abs(rational(c)) * max(abs(rational(self.lo[i])), abs(rational(self.hi[i]))) for i, c in feature.terms),
            Fraction(0))

    def feature(self, feature: Feature) -> FeatureTerm:
        """The term for a feature; the same arithmetic (bias and terms) gives the same term, whatever its name."""
        key = (feature.bias, feature.terms)
        if key not in self._features:
            self._features[key] = self._build_feature(feature, len(self._features))
        return self._features[key]

    def _build_feature(self, feature: Feature, k: int) -> FeatureTerm:
        ctx = self.ctx
        linear = q(feature.bias, ctx) + z3.Sum([q(c, ctx) * self.x[i] for i, c in feature.terms])
        magnitude = q(abs(feature.bias), ctx) + z3.Sum([q(abs(c), ctx) * self.abs_x(i) for i, c in feature.terms])
        bound = feature_error_bound(feature.bias, [c for _, c in feature.terms])
        nan, pinf, ninf = self._classes(feature)
        if bound.exact and feature.bias == 0.0 and len(feature.terms) == 1 and feature.terms[0][1] == 1.0:
            linear = self.x[feature.terms[0][0]]  # a raw input: keep the query readable
        if bound.exact or self.mode != "relaxed":
            value, error = linear, (None if bound.exact else q(bound.alpha, ctx) * magnitude + q(bound.beta, ctx))
        else:
            value = z3.Real(self.fresh(f"f{k}_{_ident(feature.name)}"), ctx)
            error = q(bound.alpha, ctx) * magnitude + q(bound.beta, ctx)
        term = FeatureTerm(value, linear, error, magnitude, bound, nan, pinf, ninf)
        if self.mode == "naive":
            term.value, term.nan, term.pinf, term.ninf = linear, False, False, False
            return term
        # an overflow (possible only if the box reaches near DBL_MAX) leaves the result NaN or +-inf; only finite
        # operands overflow, all bounded by the finite inputs' magnitude; a NaN input makes NaN whatever happens
        overflow_possible = (1 + bound.alpha) * self.max_magnitude(feature) + bound.beta >= DBL_MAX
        if overflow_possible:
            ovf = z3.Bool(self.fresh(f"f{k}_overflows"), ctx)
            flags = [z3.Bool(self.fresh(f"f{k}_is_{c}"), ctx) for c in ("nan", "pinf", "ninf")]
            finite_magnitude = q(abs(feature.bias), ctx) + z3.Sum([
                q(abs(c), ctx) * z3.If(as_z3(disj(self.nan[i], self.pinf[i], self.ninf[i]), ctx),
                                       q(0, ctx), self.abs_x(i)) for i, c in feature.terms])
            self.constraints += [
                *_at_most_one(flags),
                z3.Implies(ovf, z3.And(z3.Or(flags), as_z3(neg(nan), ctx),
                                       q(1 + bound.alpha, ctx) * finite_magnitude + q(bound.beta, ctx)
                                       >= q(DBL_MAX, ctx))),
                z3.Implies(z3.Not(ovf), z3.And([f == as_z3(c, ctx) for f, c in zip(flags, (nan, pinf, ninf))])),
            ]
            term.nan, term.pinf, term.ninf = flags
        if self.mode == "relaxed" and not bound.exact:
            fin = term.finite
            within = z3.And(linear - error <= value, value <= linear + error)
            self.constraints.append(within if fin is True else z3.Implies(as_z3(fin, ctx), within))
        return term

    def _classes(self, feature: Feature):
        """NaN / +inf / -inf of the float64 result from the inputs' classes, following the operations in order."""
        nan, pinf, ninf = False, False, False  # the bias is finite
        for i, c in feature.terms:
            xn, xp, xm = self.nan[i], self.pinf[i], self.ninf[i]
            if c == 0.0:
                pn, pp, pm = disj(xn, xp, xm), False, False  # 0 * inf is NaN
            elif c > 0:
                pn, pp, pm = xn, xp, xm
            else:
                pn, pp, pm = xn, xm, xp
            new_nan = disj(nan, pn, conj(pinf, pm), conj(ninf, pp))
            pinf = conj(neg(new_nan), disj(pinf, pp))
            ninf = conj(neg(new_nan), disj(ninf, pm))
            nan = new_nan
        return nan, pinf, ninf

    # --- splits -------------------------------------------------------------------------------
    def split(self, feature: Feature, threshold: float, missing_left: bool):
        """(goes-left, goes-right) conditions for one split in this domain's mode."""
        f = self.feature(feature)
        ctx = self.ctx
        if self.mode == "naive":
            return f.value <= q(threshold, ctx), f.value > q(threshold, ctx)
        y = float32_le_bound(threshold)
        if self.mode == "relaxed":
            left = disj(conj(f.nan, missing_left), f.ninf, conj(f.finite, f.value <= q(y, ctx)))
            return left, neg(left)
        # tight: both sides shrunk so that every nearby float64 input lands on the same side
        margin = None if f.error is None else 2 * f.error + q(2 * UNIT_ROUNDOFF, ctx) * f.magnitude + q(_TIGHT_FLOOR, ctx)
        lhs_left = f.linear <= q(y, ctx) if margin is None else f.linear + margin <= q(y, ctx)
        lhs_right = f.linear >= q(next_up(y), ctx) if margin is None else f.linear - margin >= q(next_up(y), ctx)
        left = disj(conj(f.nan, missing_left), f.ninf, conj(f.finite, lhs_left))
        right = disj(conj(f.nan, not missing_left), f.pinf, conj(f.finite, lhs_right))
        return left, right

    def compare(self, feature: Feature, op: str, c: float):
        """The condition 'float64 feature op c' (op one of > >= < <=), in this domain's mode."""
        f = self.feature(feature)
        ctx = self.ctx
        cv = q(c, ctx)
        if self.mode == "tight" and f.error is not None:
            margin = 2 * f.error + q(2 * UNIT_ROUNDOFF, ctx) * f.magnitude + q(_TIGHT_FLOOR, ctx)
            lin = {">": f.linear - margin > cv, ">=": f.linear - margin >= cv,
                   "<": f.linear + margin < cv, "<=": f.linear + margin <= cv}[op]
        elif self.mode == "tight":  # an exact feature: strict sides move to the next float, rounding cannot undo
            up, down = q(next_up(c), ctx), q(math.nextafter(c, -math.inf), ctx)
            lin = {">": f.linear >= up, ">=": f.linear >= cv, "<": f.linear <= down, "<=": f.linear <= cv}[op]
        else:
            lin = {">": f.value > cv, ">=": f.value >= cv, "<": f.value < cv, "<=": f.value <= cv}[op]
        if self.mode == "naive":
            return lin
        infinite_true = f.pinf if op in (">", ">=") else f.ninf  # NaN compares false
        return disj(infinite_true, conj(f.finite, lin))

    # --- models ---------------------------------------------------------------------------
    def state_of(self, model: z3.ModelRef) -> list[float]:
        """The model's inputs as float64 (nearest), NaN and +-inf where the model chose them."""
        state = []
        for i in range(len(self.inputs)):
            if _true_in(model, self.nan[i]):
                state.append(math.nan)
            elif _true_in(model, self.pinf[i]):
                state.append(math.inf)
            elif _true_in(model, self.ninf[i]):
                state.append(-math.inf)
            else:
                state.append(to_float64(numeral(model.eval(self.x[i], model_completion=True))))
        return state


def _at_most_one(flags) -> list:
    """Pairwise exclusion, in plain SMT-LIB2 (Z3's AtMost is not portable to other solvers)."""
    return [z3.Not(z3.And(a, b)) for k, a in enumerate(flags) for b in flags[k + 1:]]


def numeral(v) -> Fraction:
    """A Z3 integer or rational numeral as an exact Fraction."""
    if z3.is_int_value(v):
        return Fraction(v.as_long())
    return Fraction(v.numerator_as_long(), v.denominator_as_long())


def _true_in(model, flag) -> bool:
    if isinstance(flag, bool):
        return flag
    return z3.is_true(model.eval(flag, model_completion=True))


def _ident(name: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in name)


class TreeTerms:
    """A tree's splits, leaf paths and output as terms over a Domain; a split's terms are built when first needed."""

    def __init__(self, tree: Tree, domain: Domain):
        self.tree, self.domain = tree, domain
        self._splits: dict[int, tuple] = {}
        self.node_paths: dict[int, list[int]] = {}  # leaf id -> node ids from the root
        self._side: dict[int, tuple[int, bool]] = {}  # child -> (parent, is the left child)
        for nd in tree.nodes:
            if not nd.is_leaf:
                self._side[nd.left], self._side[nd.right] = (nd.id, True), (nd.id, False)
        for nd in tree.leaves:
            ids, k = [nd.id], nd.id
            while k in self._side:
                k = self._side[k][0]
                ids.append(k)
            self.node_paths[nd.id] = ids[::-1]
        self._out = None

    def split(self, k: int) -> tuple:
        """(goes-left, goes-right) at internal node k."""
        if k not in self._splits:
            nd = self.tree.nodes[k]
            self._splits[k] = self.domain.split(self.tree.features[nd.feature], nd.threshold, nd.missing_left)
        return self._splits[k]

    def conditions(self, leaf: int) -> list:
        """The split conditions from the root to leaf."""
        ids = self.node_paths[leaf]
        return [self.split(p)[0 if self._side[c][1] else 1] for p, c in zip(ids, ids[1:])]

    def path(self, leaf: int):
        return conj(*self.conditions(leaf))

    def output(self) -> z3.ArithRef:
        """The action as one nested if-then-else (relaxed mode: left and right are complements)."""
        if self._out is None:
            memo = {}
            order = []
            stack = [0]
            while stack:  # post-order without recursion (trees may be 64 deep)
                k = stack.pop()
                order.append(k)
                nd = self.tree.nodes[k]
                if not nd.is_leaf:
                    stack += [nd.left, nd.right]
            ctx = self.domain.ctx
            for k in reversed(order):
                nd = self.tree.nodes[k]
                if nd.is_leaf:
                    memo[k] = q(nd.value, ctx)
                else:
                    c = self.split(k)[0]
                    memo[k] = memo[nd.left] if c is True else memo[nd.right] if c is False else z3.If(
                        c, memo[nd.left], memo[nd.right])
            self._out = memo[0]
        return self._out

    def leaf_in(self, model) -> int:
        """The leaf whose path the model satisfies (relaxed mode)."""
        k = 0
        while not self.tree.nodes[k].is_leaf:
            nd = self.tree.nodes[k]
            k = nd.left if _true_in(model, self.split(k)[0]) else nd.right
        return k


# --- the exact float64 encoding of one path ---------------------------------------------------------
class FPDomain:
    """Float64 inputs in the box, and features computed by Z3's IEEE arithmetic exactly as treegen.tree does."""

    def __init__(self, ctx: z3.Context, inputs, box: Box):
        self.ctx, self.inputs, self.box = ctx, tuple(inputs), box
        self.sort = z3.Float64(ctx)
        self.rne = z3.RNE(ctx)
        self.x = [z3.FP(name, self.sort) for name in self.inputs]
        self.constraints = []
        for name, x in zip(self.inputs, self.x):
            lo, hi = box.interval(name)
            inside = z3.And(z3.fpLEQ(self.val(lo), x, ctx), z3.fpLEQ(x, self.val(hi), ctx))
            self.constraints.append(z3.Or(inside, z3.fpIsNaN(x, ctx), z3.fpIsInf(x, ctx)) if box.nonfinite else inside)
        self._features = {}

    def val(self, v: float):
        return z3.FPVal(float(v), None, self.sort, self.ctx)

    def feature(self, feature: Feature):
        key = (feature.bias, feature.terms)
        if key not in self._features:
            acc = self.val(feature.bias)
            for i, c in feature.terms:  # left to right, a rounded product then a rounded sum: no FMA
                acc = z3.fpAdd(self.rne, acc, z3.fpMul(self.rne, self.val(c), self.x[i], self.ctx), self.ctx)
            self._features[key] = acc
        return self._features[key]

    def split(self, feature: Feature, threshold: float, missing_left: bool):
        v = self.feature(feature)
        y = float32_le_bound(threshold)  # the rewrite prove_split_rewrites establishes for every float64 v
        left = z3.If(z3.fpIsNaN(v, self.ctx), z3.BoolVal(missing_left, self.ctx), z3.fpLEQ(v, self.val(y), self.ctx))
        return left, z3.Not(left)

    def compare(self, feature: Feature, op: str, c: float):
        v, cv = self.feature(feature), self.val(c)
        return {">": z3.fpGT, ">=": z3.fpGEQ, "<": z3.fpLT, "<=": z3.fpLEQ}[op](v, cv, self.ctx)

    def real(self, i: int):
        return z3.fpToReal(self.x[i], self.ctx)

    def path(self, tree: Tree, leaf: int) -> list:
        """Conditions for reaching leaf, from the root."""
        parent = {}
        for nd in tree.nodes:
            if not nd.is_leaf:
                parent[nd.left], parent[nd.right] = (nd.id, True), (nd.id, False)
        conds, k = [], leaf
        while k in parent:
            p, is_left = parent[k]
            nd = tree.nodes[p]
            lc, rc = self.split(tree.features[nd.feature], nd.threshold, nd.missing_left)
            conds.append(lc if is_left else rc)
            k = p
        return conds[::-1]

    def state_of(self, model) -> list[float]:
        out = []
        for x in self.x:
            bits = model.eval(z3.fpToIEEEBV(x, self.ctx), model_completion=True).as_long()
            out.append(struct.unpack("<d", struct.pack("<Q", bits))[0])
        return out


def bit_blasting_solver(ctx: z3.Context) -> z3.Solver:
    """A solver for pure floating-point queries: FP to bit-vectors to SAT (faster here than the default QF_FP)."""
    t = [z3.Tactic(name, ctx) for name in ("simplify", "fpa2bv", "simplify", "bit-blast", "sat")]
    return z3.Then(*t, ctx=ctx).solver()


def prove_split_rewrites(tree: Tree) -> dict:
    """The rewrite proof for this tree's thresholds (once per process for the same set of thresholds)."""
    pairs = tuple((t, float32_le_bound(t)) for t in sorted({nd.threshold for nd in tree.nodes if not nd.is_leaf}))
    if pairs not in _REWRITE_PROOFS:
        _REWRITE_PROOFS[pairs] = _prove_split_rewrites(pairs)
    return copy.deepcopy(_REWRITE_PROOFS[pairs])


_REWRITE_PROOFS: dict[tuple, dict] = {}


def _prove_split_rewrites(pairs: tuple) -> dict:
    """Z3 FP proof that for every node and every non-NaN float64 v:  float32(v) <= t  <=>  v <= float32_le_bound(t).

    One query for all thresholds at once (one symbolic v, one rounding, one comparison pair per threshold); UNSAT
    proves them all. Returns the query's record; a SAT answer names the node whose rewrite is wrong.
    """
    ctx = z3.Context()
    f64, f32, rne = z3.Float64(ctx), z3.Float32(ctx), z3.RNE(ctx)
    v = z3.FP("v", f64)
    as_sklearn = z3.fpToFP(rne, z3.fpToFP(rne, v, f32, ctx), f64, ctx)  # float32(v), widened back exactly
    mismatch = [z3.fpLEQ(as_sklearn, z3.FPVal(t, None, f64, ctx), ctx) !=
                z3.fpLEQ(v, z3.FPVal(y, None, f64, ctx), ctx) for t, y in pairs]
    solver = bit_blasting_solver(ctx)
    solver.add(z3.Not(z3.fpIsNaN(v, ctx)))
    if mismatch:
        solver.add(z3.Or(mismatch))
    else:
        solver.add(z3.BoolVal(False, ctx))
    record, model = run_query(solver, "split rewrite float32(v) <= t  <=>  v <= y, every node")
    record["thresholds"] = len(pairs)
    if model is not None:
        bits = model.eval(z3.fpToIEEEBV(v, ctx), model_completion=True).as_long()
        bad_v = struct.unpack("<d", struct.pack("<Q", bits))[0]
        wrong = [t for t, y in pairs if (float(np.float32(bad_v)) <= t) != (bad_v <= y)]
        record["wrong"] = {"v": bad_v.hex(), "thresholds": [t.hex() for t in wrong]}
    return record
