"""Translation validation: prove with Z3 that an exported act function computes exactly the tree file's function.

The emitted code is parsed back (Python with `ast`; C with pycparser after the system C preprocessor) and
executed symbolically over Z3 float64 inputs, NaN, +-inf, -0 and subnormals included, giving one term for the
value it returns. The tree file's function is encoded independently, from the file's own semantics (features in
float64 in file order, NaN to `missing`, else left iff float32(v) <= threshold, the float32 cast an IEEE
round-to-nearest-even conversion), so the proof also covers the exporters' float32_le_bound rewrite and their
simplifications. Only the subset of Python and C the exporters emit is understood; anything else is an error.

Bit-blasting both whole terms at once does not finish in minutes (two different adders behind a shared
multiplier), so the claim is split (see `_prove_equal`): the compared expressions are matched to the tree's
features by a small rewrite system that keeps every comparison's outcome (documented at `_normalise`), each
node's float32 test is proved equal to one float64 comparison by Z3, and Z3 then compares the two decision
structures over free feature variables. A difference found there is searched for among real inputs, so every
counterexample is a real input on which the tree module and the code disagree.

C is read as ISO C99 with FLT_EVAL_METHOD 0 and no contraction (each operation rounded once), which is what
the emitted source pins with #error and FP_CONTRACT pragmas; the report's `assumptions` say whether it does.
"""

from __future__ import annotations

import ast
import math
import os
import re
import shlex
import shutil
import struct
import subprocess
import time
from pathlib import Path

import z3

from treegen import tree as tree_mod
from treegen.errors import TreegenError

DEFAULT_RLIMIT = 200_000_000
LANGUAGES = {"py": "py", "python": "py", "c": "c"}
RNE = z3.RNE()
F64 = z3.Float64()
F32 = z3.Float32()


class Unsupported(TreegenError):
    """The code uses a construct outside the subset the exporters emit, so nothing can be proved about it."""


def validate_translation(tree, path, language: str, rlimit: int = DEFAULT_RLIMIT) -> dict:
    """Prove or refute: act in the emitted file equals the tree file's function on every float64 input.

    tree: a Tree or a tree file path; path: the emitted .py or .c; language: "py" or "c".
    Returns {"property", "verdict": "proved"|"refuted"|"unknown", "counterexample": None or
    {"inputs": {name: float}, "tree": float, "code": float}, "seconds", "rlimit" (used), plus context}.
    """
    t = tree if isinstance(tree, tree_mod.Tree) else tree_mod.load(tree)
    path = Path(path)
    lang = LANGUAGES.get(language)
    if lang is None:
        raise TreegenError(f"translation validation: unknown language {language!r}; choose py or c")
    if not path.is_file():
        raise TreegenError(f"{path}: no such generated source file")
    started = time.perf_counter()
    inputs = [z3.FP(f"in_{i}_{name}", F64) for i, name in enumerate(t.inputs)]
    assumptions = ["float64 inputs and IEEE 754 binary64 arithmetic, round to nearest even, one rounding per operation"]
    if lang == "py":
        code = python_act_term(path, inputs)
    else:
        code = c_act_term(path, inputs, assumptions)
    prover = _Prover(rlimit)
    verdict, witness, method = _prove_equal(t, inputs, code, prover)
    function = "act" if lang == "py" else "<prefix>_act"
    report = {
        "property": (f"{function} in {path.name} returns the tree file's action (sha256 {t.sha256}) for every "
                     f"float64 input, NaN and +-inf included"),
        "verdict": verdict,
        "counterexample": None,
        "seconds": round(time.perf_counter() - started, 3),
        "rlimit": prover.used,
        "rlimit_budget": int(rlimit),
        "method": method,
        "queries": prover.queries,
        "assumptions": assumptions,
        "language": lang,
        "path": str(path),
        "tree_sha256": t.sha256,
    }
    if verdict == "refuted":
        reference = tree_term(t, inputs)
        report["counterexample"] = {
            "inputs": {name: _fp_value(witness, x) for name, x in zip(t.inputs, inputs)},
            "tree": _fp_value(witness, reference),
            "code": _fp_value(witness, code),
        }
    elif verdict == "unknown":
        report["reason"] = prover.reason
    return report


class _Prover:
    """Z3 checks sharing one resource budget; counts what they used (Z3's rlimit counter is global)."""

    def __init__(self, rlimit: int):
        self.budget = int(rlimit)
        self.used = 0
        self.queries = 0
        self.reason = ""

    def check(self, *constraints):
        """(z3 result, model or None) for the conjunction of constraints, within what is left of the budget."""
        solver = z3.Then("simplify", "fpa2bv", "simplify", "bit-blast", "sat").solver()
        left = self.budget - self.used
        if left <= 0:
            self.reason = "rlimit budget spent"
            return z3.unknown, None
        solver.set("rlimit", left)
        solver.add(*constraints)
        before = _rlimit_count(solver)
        result = solver.check()
        self.used += max(0, _rlimit_count(solver) - before)
        self.queries += 1
        if result == z3.unknown:
            self.reason = solver.reason_unknown()
        return result, solver.model() if result == z3.sat else None

    def valid(self, claim) -> bool:
        return self.check(z3.Not(claim))[0] == z3.unsat


def _prove_equal(t: tree_mod.Tree, inputs: list, code, prover: _Prover):
    """(verdict, model with the inputs or None, method). Abstraction first, the whole query as a fallback.

    1. Each expression the code compares is matched to one of the tree's features: both are normalised with
       rules that keep every comparison's outcome (see `_normalise`) and must then be the same term. Each is
       replaced by a fresh float64 variable for that feature.
    2. Each tree node's test If(isNaN v, missing, float32(v) <= t) is proved by Z3 equal, for every float64 v,
       to the single comparison the exporters are meant to emit, and replaced by it.
    3. Z3 compares the two abstracted terms. Unsat proves the claim: every replacement kept the outcome of every
       test, and the feature variables range over at least the values the features can take together. Sat
       gives a region (the tests along both paths), which is searched for real inputs; a region without any
       is ruled out and the comparison repeated.
    """
    features = _feature_terms(t, inputs)
    variables = [z3.FP(f"feature_{k}", F64) for k in range(len(features))]
    normal_code = _normalise_compared(code, {})
    normal_features = [_normalise(f, {}) for f in features]
    mapping = {}
    for operand in _compared_operands(normal_code):
        k = next((k for k, f in enumerate(normal_features) if f.eq(operand)), None)
        if k is None:
            return _monolithic(t, inputs, code, prover)
        mapping[operand.get_id()] = (operand, variables[k])
    code_abs = z3.substitute(normal_code, *mapping.values()) if mapping else normal_code
    if not _only_compared(code_abs, variables):
        return _monolithic(t, inputs, code, prover)
    tree_abs = tree_term(t, variables, atom=lambda nd, v: _simple_test(nd, v, prover))
    abstract = [code_abs != tree_abs]
    back = [(v, f) for v, f in zip(variables, features)]
    for _ in range(MAX_REFINEMENTS):
        result, model = prover.check(*abstract)
        if result == z3.unsat:
            return "proved", None, "abstraction"
        if result != z3.sat:
            return "unknown", None, "abstraction"
        region = _path_tests(code_abs, model) + _path_tests(tree_abs, model)
        result, witness = prover.check(*[z3.substitute(lit, *back) for lit in region])
        if result == z3.sat and z3.is_true(witness.eval(code != tree_term(t, inputs), model_completion=True)):
            return "refuted", witness, "abstraction"
        if result != z3.unsat and result != z3.sat:
            return "unknown", None, "abstraction"
        abstract.append(z3.Not(z3.And(*region)))  # no input reaches this region (or it shows no difference)
    return _monolithic(t, inputs, code, prover)


MAX_REFINEMENTS = 32
_COMPARISONS = (z3.Z3_OP_FPA_LE, z3.Z3_OP_FPA_LT, z3.Z3_OP_FPA_GT, z3.Z3_OP_FPA_GE, z3.Z3_OP_FPA_EQ,
                z3.Z3_OP_FPA_IS_NAN)


def _monolithic(t, inputs, code, prover):
    result, model = prover.check(code != tree_term(t, inputs))
    verdict = "proved" if result == z3.unsat else "refuted" if result == z3.sat else "unknown"
    return verdict, model, "whole query"


def _walk(term):
    """Every distinct subterm of a term, once."""
    seen, stack = set(), [term]
    while stack:
        e = stack.pop()
        if e.get_id() in seen:
            continue
        seen.add(e.get_id())
        yield e
        if z3.is_app(e):
            stack.extend(e.children())


def _is_ground(e) -> bool:
    return not z3.z3util.get_vars(e)


def _constant(e):
    """The float a ground float64 term stands for, or None (not ground, not float64, or NaN)."""
    if not z3.is_fp(e) or e.sort() != F64 or not _is_ground(e):
        return None
    if z3.is_true(z3.simplify(z3.fpIsNaN(e))):
        return None
    bits = z3.simplify(z3.fpToIEEEBV(e)).as_long()
    return struct.unpack("<d", struct.pack("<Q", bits))[0]


def _normalise(e, memo):
    """A float64 expression rewritten so that every comparison of it has the same outcome:
    1*x -> x (exact), +0 + x and x + +0 -> x (at most the sign of a zero changes), x - y -> x + -y (IEEE
    defines it so), c*x with c < 0 -> -((-c)*x) (rounding to nearest is symmetric), --x -> x. Changing the
    sign of a zero inside +, -, * changes at most the sign of a zero result, so the rules compose; no rule
    touches division, where it would not."""
    key = e.get_id()
    if key in memo:
        return memo[key]
    out = e
    if z3.is_app(e) and e.num_args() and _constant(e) is None:
        kids = [_normalise(c, memo) if z3.is_fp(c) else c for c in e.children()]
        kind = e.decl().kind()
        if kind == z3.Z3_OP_FPA_MUL and _is_rne(kids[0]):
            a, b = kids[1], kids[2]
            ca, cb = _constant(a), _constant(b)
            if ca == 1.0:
                out = b
            elif cb == 1.0:
                out = a
            elif ca is not None and math.copysign(1.0, ca) < 0:
                out = _normalise(z3.fpNeg(z3.fpMul(RNE, _fp64(-ca), b)), memo)
            elif cb is not None and math.copysign(1.0, cb) < 0:
                out = _normalise(z3.fpNeg(z3.fpMul(RNE, a, _fp64(-cb))), memo)
            else:
                out = z3.fpMul(RNE, a, b)
        elif kind == z3.Z3_OP_FPA_ADD and _is_rne(kids[0]):
            a, b = kids[1], kids[2]
            if _is_positive_zero(a):
                out = b
            elif _is_positive_zero(b):
                out = a
            else:
                out = z3.fpAdd(RNE, a, b)
        elif kind == z3.Z3_OP_FPA_SUB and _is_rne(kids[0]):
            out = _normalise(z3.fpAdd(RNE, kids[1], z3.fpNeg(kids[2])), memo)
        elif kind == z3.Z3_OP_FPA_NEG:
            inner = kids[0]
            out = inner.children()[0] if z3.is_app(inner) and inner.decl().kind() == z3.Z3_OP_FPA_NEG else z3.fpNeg(inner)
        else:
            out = e.decl()(*kids)
    memo[key] = out
    return out


def _is_rne(e) -> bool:
    return z3.is_app(e) and e.decl().kind() == z3.Z3_OP_FPA_RM_NEAREST_TIES_TO_EVEN


def _is_positive_zero(e) -> bool:
    c = _constant(e)
    return c == 0.0 and math.copysign(1.0, c) > 0


def _normalise_compared(term, memo):
    """The code term with `_normalise` applied to the operands of its comparisons only: a returned value keeps
    its exact bits."""
    key = term.get_id()
    if key in memo:
        return memo[key]
    out = term
    if z3.is_app(term) and term.num_args():
        if term.decl().kind() in _COMPARISONS:
            out = term.decl()(*[_normalise(c, {}) for c in term.children()])
        else:
            out = term.decl()(*[_normalise_compared(c, memo) for c in term.children()])
    memo[key] = out
    return out


def _compared_operands(term) -> list:
    operands = {}
    for e in _walk(term):
        if z3.is_app(e) and e.decl().kind() in _COMPARISONS:
            for child in e.children():
                if not _is_ground(child):
                    operands.setdefault(child.get_id(), child)
    return list(operands.values())


def _only_compared(term, variables) -> bool:
    """True when no input is left and each feature variable occurs only as an operand of a comparison."""
    names = {str(v) for v in variables}
    if {str(v) for v in z3.z3util.get_vars(term)} - names:
        return False
    for e in _walk(term):
        if z3.is_app(e) and e.decl().kind() not in _COMPARISONS:
            if any(z3.is_const(c) and str(c) in names for c in e.children()):
                return False
    return str(term) not in names


_NODE_LEMMAS: dict = {}


def _simple_test(nd, v, prover):
    """The node's test as one float64 comparison against float32_le_bound(threshold), NaN to its missing side,
    where Z3 proves that equal to the file's float32 rule for every float64 v; else the rule itself."""
    bound = tree_mod.float32_le_bound(nd.threshold)
    key = (struct.pack("<d", nd.threshold), struct.pack("<d", bound), nd.missing_left)

    def form(x):
        b = _fp64(bound)
        return z3.Not(z3.fpGT(x, b)) if nd.missing_left else z3.fpLEQ(x, b)

    if key not in _NODE_LEMMAS:  # one lemma per (threshold, missing side), over its own variable
        x = z3.FP("lemma_v", F64)
        _NODE_LEMMAS[key] = prover.valid(_float32_rule(nd, x) == form(x))
    return form(v) if _NODE_LEMMAS[key] else _float32_rule(nd, v)


def _path_tests(term, model) -> list:
    """The tests an ITE term takes on its way to its value under a model, as literals."""
    literals = []
    while z3.is_app(term) and term.decl().kind() == z3.Z3_OP_ITE:
        cond, then, other = term.children()
        taken = z3.is_true(model.eval(cond, model_completion=True))
        literals.append(cond if taken else z3.Not(cond))
        term = then if taken else other
    return literals


# --- the tree file's function, from its own semantics --------------------------------------------------
def _fp64(value: float) -> z3.FPRef:
    """An exact float64 constant (built from its bits, so no decimal parsing is involved)."""
    bits = struct.unpack("<Q", struct.pack("<d", float(value)))[0]
    return z3.fpBVToFP(z3.BitVecVal(bits, 64), F64)


def _feature_terms(t: tree_mod.Tree, inputs: list) -> list:
    """Every feature as the file defines it: bias + c1*x1 + c2*x2 ..., left to right, each operation rounded."""
    features = []
    for f in t.features:
        acc = _fp64(f.bias)
        for i, c in f.terms:
            acc = z3.fpAdd(RNE, acc, z3.fpMul(RNE, _fp64(c), inputs[i]))
        features.append(acc)
    return features


def _float32_rule(nd, v):
    """The tree file's test: NaN goes to `missing`, else left iff float32(v) <= threshold."""
    as_f32 = z3.fpFPToFP(RNE, z3.fpFPToFP(RNE, v, F32), F64)  # float32(v), exactly widened back
    return z3.If(z3.fpIsNaN(v), z3.BoolVal(nd.missing_left), z3.fpLEQ(as_f32, _fp64(nd.threshold)))


def tree_term(t: tree_mod.Tree, inputs: list, atom=None) -> z3.FPRef:
    """The tree's action as one Z3 term over float64 inputs (or over feature variables, with `atom`)."""
    if atom is None:
        features, test = _feature_terms(t, inputs), _float32_rule
    else:
        features, test = inputs, atom
    order, stack = [], [0]
    while stack:  # children before parents, without recursion (trees may be 64 deep)
        k = stack.pop()
        order.append(k)
        nd = t.nodes[k]
        if not nd.is_leaf:
            stack += [nd.left, nd.right]
    value = {}
    for k in reversed(order):
        nd = t.nodes[k]
        if nd.is_leaf:
            value[k] = _fp64(nd.value)
        else:
            value[k] = z3.If(test(nd, features[nd.feature]), value[nd.left], value[nd.right])
    return value[0]


# --- symbolic execution of the emitted subset -------------------------------------------------------------
class _Obs:
    """The observation parameter: indexing it gives an input."""

    def __init__(self, inputs):
        self.inputs = inputs

    def at(self, index, where: str):
        if not isinstance(index, int) or not 0 <= index < len(self.inputs):
            raise Unsupported(f"{where}: obs[{index!r}] is not one of the {len(self.inputs)} inputs")
        return self.inputs[index]


def _run(stmts: list, env: dict, execute, where: str):
    """Execute a statement list with its continuation; returns the FP term of the value returned."""
    for k, stmt in enumerate(stmts):
        outcome = execute(stmt, env)
        if outcome is None:
            continue
        kind, payload = outcome
        if kind == "return":
            return payload
        if kind == "if":  # (condition, then-statements, else-statements): both continue with the rest
            cond, then_stmts, else_stmts = payload
            rest = list(stmts[k + 1:])
            return z3.If(cond, _run(list(then_stmts) + rest, dict(env), execute, where),
                         _run(list(else_stmts) + rest, dict(env), execute, where))
        if kind == "block":
            return _run(list(payload) + list(stmts[k + 1:]), env, execute, where)
    raise Unsupported(f"{where}: a path through act ends without returning a value")


def _int_constant(v: int, where: str):
    if abs(v) > 2**53:
        raise Unsupported(f"{where}: integer constant {v} is not exactly a float64")
    return _fp64(float(v))


# Python ---------------------------------------------------------------------------------------------------
def python_act_term(path: Path, inputs: list) -> z3.FPRef:
    """The value `act(obs)` in a Python module returns, as a Z3 term."""
    where = str(path)
    try:
        module = ast.parse(path.read_text(), filename=where)
    except SyntaxError as e:
        raise Unsupported(f"{where}: not valid Python ({e.msg}, line {e.lineno})") from None
    acts = [n for n in module.body if isinstance(n, ast.FunctionDef) and n.name == "act"]
    if len(acts) != 1:
        raise Unsupported(f"{where}: expected one top-level function act(obs), found {len(acts)}")
    fn = acts[0]
    args = fn.args
    if len(args.args) != 1 or args.vararg or args.kwarg or args.kwonlyargs or args.posonlyargs or fn.decorator_list:
        raise Unsupported(f"{where}: act must take exactly one parameter and have no decorators")
    env = {args.args[0].arg: _Obs(inputs)}
    return _run(fn.body, env, lambda s, e: _py_stmt(s, e, where), where)


def _py_stmt(s, env, where):
    at = f"{where}:{getattr(s, 'lineno', '?')}"
    if isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant) and isinstance(s.value.value, str):
        return None  # docstring
    if isinstance(s, ast.Pass):
        return None
    if isinstance(s, ast.Assign) and len(s.targets) == 1:
        target = s.targets[0]
        if isinstance(target, ast.Name):
            env[target.id] = _py_value(s.value, env, at)
            return None
        if isinstance(target, ast.Tuple) and all(isinstance(e, ast.Name) for e in target.elts):
            values = _py_unpack(s.value, env, at)
            if len(values) != len(target.elts):
                raise Unsupported(f"{at}: unpacking {len(values)} inputs into {len(target.elts)} names")
            for e, v in zip(target.elts, values):
                env[e.id] = v
            return None
    if isinstance(s, ast.If):
        return ("if", (_py_bool(s.test, env, at), s.body, s.orelse))
    if isinstance(s, ast.Return) and s.value is not None:
        return ("return", _py_value(s.value, env, at))
    raise Unsupported(f"{at}: statement {type(s).__name__} is outside the subset the exporter emits")


def _py_unpack(node, env, at):
    """`obs` or `map(float, obs)` unpacked into all inputs."""
    if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "map"
            and len(node.args) == 2 and not node.keywords and isinstance(node.args[0], ast.Name)
            and node.args[0].id == "float" and "float" not in env):
        node = node.args[1]
    if isinstance(node, ast.Name) and isinstance(env.get(node.id), _Obs):
        return list(env[node.id].inputs)
    raise Unsupported(f"{at}: only `obs` or `map(float, obs)` may be unpacked")


def _py_value(node, env, at):
    if isinstance(node, ast.Constant) and type(node.value) in (int, float):
        return _fp64(node.value) if isinstance(node.value, float) else _int_constant(node.value, at)
    if isinstance(node, ast.Name):
        v = env.get(node.id)
        if v is None or isinstance(v, _Obs):
            raise Unsupported(f"{at}: {node.id!r} is not a number defined before this point")
        return v
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "float" \
            and "float" not in env and len(node.args) == 1 and not node.keywords:
        return _py_value(node.args[0], env, at)  # float() of a float64 is the identity
    if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name) and isinstance(env.get(node.value.id), _Obs):
        index = node.slice
        if isinstance(index, ast.Constant) and type(index.value) is int:
            return env[node.value.id].at(index.value, at)
        raise Unsupported(f"{at}: obs must be indexed by an integer constant")
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        v = _py_value(node.operand, env, at)
        return z3.fpNeg(v) if isinstance(node.op, ast.USub) else v
    if isinstance(node, ast.BinOp):
        ops = {ast.Add: z3.fpAdd, ast.Sub: z3.fpSub, ast.Mult: z3.fpMul, ast.Div: z3.fpDiv}
        op = ops.get(type(node.op))
        if op is None:
            raise Unsupported(f"{at}: operator {type(node.op).__name__} is outside the emitted subset")
        if all(isinstance(x, ast.Constant) and type(x.value) is int for x in (node.left, node.right)):
            raise Unsupported(f"{at}: integer arithmetic is outside the emitted subset")
        return op(RNE, _py_value(node.left, env, at), _py_value(node.right, env, at))
    raise Unsupported(f"{at}: expression {type(node).__name__} is outside the subset the exporter emits")


_COMPARE = {ast.Lt: z3.fpLT, ast.LtE: z3.fpLEQ, ast.Gt: z3.fpGT, ast.GtE: z3.fpGEQ, ast.Eq: z3.fpEQ,
            ast.NotEq: lambda a, b: z3.Not(z3.fpEQ(a, b))}


def _py_bool(node, env, at):
    if isinstance(node, ast.Compare):
        terms, left = [], _py_value(node.left, env, at)
        for op, comparator in zip(node.ops, node.comparators):
            fn = _COMPARE.get(type(op))
            if fn is None:
                raise Unsupported(f"{at}: comparison {type(op).__name__} is outside the emitted subset")
            right = _py_value(comparator, env, at)
            terms.append(fn(left, right))
            left = right
        return z3.And(*terms) if len(terms) > 1 else terms[0]
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
        return z3.Not(_py_bool(node.operand, env, at))
    if isinstance(node, ast.BoolOp):
        parts = [_py_bool(v, env, at) for v in node.values]
        return z3.And(*parts) if isinstance(node.op, ast.And) else z3.Or(*parts)
    if isinstance(node, ast.Constant) and isinstance(node.value, bool):
        return z3.BoolVal(node.value)
    raise Unsupported(f"{at}: condition {type(node).__name__} is outside the subset the exporter emits")


# C --------------------------------------------------------------------------------------------------------
_CONTRACTION_PINS = re.compile(r'#\s*pragma\s+(STDC\s+FP_CONTRACT\s+OFF|GCC\s+optimize\s*\(\s*"fp-contract=off"\s*\))')


def c_act_term(path: Path, inputs: list, assumptions: list | None = None) -> z3.FPRef:
    """The value `<prefix>_act(obs)` in a C file returns, as a Z3 term (the file is preprocessed by cc -E).

    C is read as ISO C99 with FLT_EVAL_METHOD 0 and no contraction; whether the preprocessed source pins
    contraction off for this compiler is added to `assumptions`."""
    from pycparser import c_ast, c_parser

    where = str(path)
    text = _preprocess(path)
    if assumptions is not None:
        pinned = bool(_CONTRACTION_PINS.search(text))
        assumptions.append("C: no fused multiply-add (" + ("pinned by a pragma in the source for this compiler"
                           if pinned else "NOT pinned in the source: compile with -ffp-contract=off") + ")")
    try:
        unit = c_parser.CParser().parse(text, filename=where)
    except Exception as e:  # pycparser raises ParseError and plain errors for odd input
        raise Unsupported(f"{where}: pycparser cannot read the preprocessed file ({e})") from None
    acts = [n for n in unit.ext if isinstance(n, c_ast.FuncDef) and n.decl.name.endswith("_act")]
    preferred = [n for n in acts if n.decl.name == f"{path.stem}_act"]
    acts = preferred or acts
    if len(acts) != 1:
        raise Unsupported(f"{where}: expected one function <prefix>_act, found {[n.decl.name for n in acts]}")
    fn = acts[0]
    params = fn.decl.type.args.params if fn.decl.type.args else []
    if len(params) != 1 or not _is_double_array(params[0].type):
        raise Unsupported(f"{where}: {fn.decl.name} must take one parameter `const double obs[N]`")
    if _type_names(fn.decl.type.type) != ["double"]:
        raise Unsupported(f"{where}: {fn.decl.name} must return double")
    env = {params[0].name: _Obs(inputs)}
    if any(isinstance(n, c_ast.FuncDef) and n.decl.name == "rounded" and _is_identity(n) for n in unit.ext):
        env[_ROUNDED] = True
    return _run(fn.body.block_items or [], env, lambda s, e: _c_stmt(s, e, where), where)


_ROUNDED = "rounded()"  # env key (not a C identifier): the unit defines rounded(p) as `return p;` once asm is gone


def _is_identity(fn) -> bool:
    """A one-parameter function whose body, empty statements aside, is `return <the parameter>;`."""
    from pycparser import c_ast

    params = fn.decl.type.args.params if fn.decl.type.args else []
    body = [s for s in (fn.body.block_items or []) if not isinstance(s, c_ast.EmptyStatement)]
    return len(params) == 1 and len(body) == 1 and isinstance(body[0], c_ast.Return) \
        and isinstance(body[0].expr, c_ast.ID) and body[0].expr.name == params[0].name


def _preprocess(path: Path) -> str:
    cc = shlex.split(os.environ.get("CC", "")) or ["cc"]
    if shutil.which(cc[0]) is None:
        raise TreegenError(f"{path}: validating C needs a C preprocessor; no C compiler ({cc[0]!r}) was found")
    # rounded()'s empty asm (an optimisation barrier, no value change) is dropped: pycparser cannot read asm
    cmd = [*cc, "-E", "-P", "-std=c99", "-D__asm__(x)=", f"-I{path.parent}", str(path)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise Unsupported(f"{path}: the C preprocessor failed:\n{proc.stderr.strip()}")
    return proc.stdout


def _type_names(t) -> list[str]:
    from pycparser import c_ast

    if isinstance(t, c_ast.TypeDecl) and isinstance(t.type, c_ast.IdentifierType):
        return list(t.type.names)
    return []


def _is_double_array(t) -> bool:
    from pycparser import c_ast

    return isinstance(t, (c_ast.ArrayDecl, c_ast.PtrDecl)) and _type_names(t.type) == ["double"]


def _c_stmt(s, env, where):
    from pycparser import c_ast

    at = f"{where}:{s.coord.line if s.coord else '?'}"
    if isinstance(s, c_ast.Decl):
        if _type_names(s.type) != ["double"] or s.init is None:
            raise Unsupported(f"{at}: only initialised double locals are in the emitted subset ({s.name})")
        env[s.name] = _c_value(s.init, env, at)
        return None
    if isinstance(s, c_ast.Assignment) and s.op == "=" and isinstance(s.lvalue, c_ast.ID) \
            and s.lvalue.name in env and not isinstance(env[s.lvalue.name], _Obs):
        env[s.lvalue.name] = _c_value(s.rvalue, env, at)
        return None
    if isinstance(s, c_ast.Cast) and _type_names(s.to_type.type) == ["void"] and isinstance(s.expr, c_ast.ID):
        return None  # (void)obs;
    if isinstance(s, (c_ast.EmptyStatement, c_ast.Pragma)):
        return None
    if isinstance(s, c_ast.Compound):
        return ("block", s.block_items or [])
    if isinstance(s, c_ast.If):
        return ("if", (_c_bool(s.cond, env, at), _c_block(s.iftrue), _c_block(s.iffalse)))
    if isinstance(s, c_ast.Return) and s.expr is not None:
        return ("return", _c_value(s.expr, env, at))
    raise Unsupported(f"{at}: statement {type(s).__name__} is outside the subset the exporter emits")


def _c_block(s) -> list:
    from pycparser import c_ast

    if s is None:
        return []
    if isinstance(s, c_ast.Compound):
        return list(s.block_items or [])
    return [s]


def _c_constant(node, at):
    text = node.value.lower()
    if node.type in ("double", "float"):
        suffix = text[-1] if text[-1] in "fl" else ""
        body = text[:-1] if suffix else text
        value = float.fromhex(body) if body.startswith(("0x", "-0x")) else float(body)
        if suffix == "l":
            raise Unsupported(f"{at}: long double constant {node.value} is outside the emitted subset")
        if suffix == "f":
            return z3.fpFPToFP(RNE, z3.fpFPToFP(RNE, _fp64(value), F32), F64)
        return _fp64(value)
    if node.type in ("int", "unsigned int", "long int", "unsigned long int"):
        return int(text.rstrip("ul"), 0)
    raise Unsupported(f"{at}: constant {node.value} of type {node.type} is outside the emitted subset")


def _c_value(node, env, at):
    from pycparser import c_ast

    if isinstance(node, c_ast.Constant):
        v = _c_constant(node, at)
        return _int_constant(v, at) if isinstance(v, int) else v
    if isinstance(node, c_ast.ID):
        v = env.get(node.name)
        if v is None or isinstance(v, _Obs):
            raise Unsupported(f"{at}: {node.name!r} is not a double defined before this point")
        return v
    if isinstance(node, c_ast.ArrayRef) and isinstance(node.name, c_ast.ID) and isinstance(env.get(node.name.name), _Obs):
        if isinstance(node.subscript, c_ast.Constant) and node.subscript.type == "int":
            return env[node.name.name].at(_c_constant(node.subscript, at), at)
        raise Unsupported(f"{at}: obs must be indexed by an integer constant")
    if isinstance(node, c_ast.UnaryOp) and node.op in ("-", "+"):
        v = _c_value(node.expr, env, at)
        return z3.fpNeg(v) if node.op == "-" else v
    if isinstance(node, c_ast.BinaryOp) and node.op in ("+", "-", "*", "/"):
        if all(isinstance(x, c_ast.Constant) and x.type == "int" for x in (node.left, node.right)):
            raise Unsupported(f"{at}: integer arithmetic is outside the emitted subset")
        op = {"+": z3.fpAdd, "-": z3.fpSub, "*": z3.fpMul, "/": z3.fpDiv}[node.op]
        return op(RNE, _c_value(node.left, env, at), _c_value(node.right, env, at))
    if isinstance(node, c_ast.TernaryOp):
        return z3.If(_c_bool(node.cond, env, at), _c_value(node.iftrue, env, at), _c_value(node.iffalse, env, at))
    if isinstance(node, c_ast.FuncCall) and isinstance(node.name, c_ast.ID) and node.name.name == "rounded" \
            and env.get(_ROUNDED) and node.args is not None and len(node.args.exprs) == 1:
        return _c_value(node.args.exprs[0], env, at)  # the emitted rounded(p) returns p, already rounded to double
    raise Unsupported(f"{at}: expression {type(node).__name__} is outside the subset the exporter emits")


_C_COMPARE = {"<": z3.fpLT, "<=": z3.fpLEQ, ">": z3.fpGT, ">=": z3.fpGEQ, "==": z3.fpEQ,
              "!=": lambda a, b: z3.Not(z3.fpEQ(a, b))}


def _c_bool(node, env, at):
    from pycparser import c_ast

    if isinstance(node, c_ast.BinaryOp) and node.op in _C_COMPARE:
        return _C_COMPARE[node.op](_c_value(node.left, env, at), _c_value(node.right, env, at))
    if isinstance(node, c_ast.BinaryOp) and node.op in ("&&", "||"):
        parts = (_c_bool(node.left, env, at), _c_bool(node.right, env, at))
        return z3.And(*parts) if node.op == "&&" else z3.Or(*parts)
    if isinstance(node, c_ast.UnaryOp) and node.op == "!":
        return z3.Not(_c_bool(node.expr, env, at))
    raise Unsupported(f"{at}: condition {type(node).__name__} is outside the subset the exporter emits")


# --- reading results back -------------------------------------------------------------------------------
def _fp_value(model, term) -> float:
    """A float64 term's value in a model, as a Python float (NaN, +-inf, -0 kept)."""
    if z3.is_true(model.eval(z3.fpIsNaN(term), model_completion=True)):
        return math.nan
    bits = model.eval(z3.fpToIEEEBV(term), model_completion=True).as_long()
    return struct.unpack("<d", struct.pack("<Q", bits))[0]


def _rlimit_count(solver) -> int:
    stats = solver.statistics()
    for key in stats.keys():
        if key == "rlimit count":
            return int(stats.get_key_value(key))
    return 0
