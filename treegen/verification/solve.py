"""Running Z3 queries (time, rlimit, SMT-LIB2 hash) and deciding a property: prove with the relaxed encoding,
refute only with a float64 witness that replays, refining spurious relaxed models until one or the other."""

from __future__ import annotations

from dataclasses import dataclass, field

import z3

from treegen.verification.encoding import Domain, FPDomain, as_z3, bit_blasting_solver
from treegen.verification.query import run_query

MAX_REFINEMENTS = 256  # blocked spurious cases before giving up as unknown


class EncodingBug(RuntimeError):
    """An exact (IEEE) model that does not replay in the tree module: the encoding and treegen.tree disagree."""


@dataclass
class Outcome:
    verdict: str  # proved | refuted | unknown
    queries: list = field(default_factory=list)
    state: list | None = None
    case: tuple | None = None
    found_by: str | None = None  # which encoding produced the witness
    note: str | None = None


class Problem:
    """A property's negation: 'some state in the box violates it', split into cases (a leaf, or a pair of leaves)."""

    inputs: tuple
    box: object

    def relaxed(self, dom: Domain):
        """The violation over the relaxed domain, as a Z3 Boolean term."""
        raise NotImplementedError

    def case_of(self, dom: Domain, model) -> tuple:
        raise NotImplementedError

    def case(self, dom, key: tuple):
        """The violation restricted to one case, in dom's encoding (relaxed, tight or FPDomain)."""
        raise NotImplementedError

    def violated_output(self, state: list[float], output: float) -> bool:
        """Does this action at this state violate the property (for replays through exported code too)?"""
        raise NotImplementedError

    def violated(self, state: list[float]) -> bool:
        """Does this float64 state violate the property in the tree module (the ground truth)?"""
        return self.violated_output(state, float(self.tree.predict([state])[0]))


def _solver(ctx, dom, formula):
    """A solver holding formula and the domain's constraints (read after formula is built: it may add some)."""
    s = z3.Solver(ctx=ctx)
    s.add(*dom.constraints)
    s.add(as_z3(formula, ctx))
    return s


def decide(problem: Problem, ctx: z3.Context) -> Outcome:
    """Proved if the relaxed query is UNSAT; refuted with the first candidate that replays; unknown otherwise."""
    dom = Domain(ctx, problem.inputs, problem.box, "relaxed")
    violation = problem.relaxed(dom)
    solver = _solver(ctx, dom, violation)
    n_constraints = len(dom.constraints)
    out = Outcome("unknown")
    blocked = 0
    while True:
        record, model = run_query(solver, "violation (relaxed)" if not blocked else
                                  f"violation (relaxed, {blocked} spurious cases blocked)")
        out.queries.append(record)
        if record["result"] == "unsat":
            out.verdict = "proved"
            return out
        if record["result"] != "sat":
            out.note = f"Z3 answered unknown: {record.get('reason')}"
            return out
        key = problem.case_of(dom, model)
        state = dom.state_of(model)
        if problem.violated(state):
            return _refuted(out, state, key, "relaxed model rounded to float64")
        tight = Domain(ctx, problem.inputs, problem.box, "tight")
        formula = problem.case(tight, key)
        rec, tmodel = run_query(_solver(ctx, tight, formula), f"witness {key} (tight)")
        out.queries.append(rec)
        if tmodel is not None:
            state = tight.state_of(tmodel)
            if problem.violated(state):
                return _refuted(out, state, key, "tight model rounded to float64")
        fp = FPDomain(ctx, problem.inputs, problem.box)
        s = bit_blasting_solver(ctx) if not getattr(problem, "mixes_reals", False) else z3.Solver(ctx=ctx)
        formula = problem.case(fp, key)
        s.add(*fp.constraints)
        s.add(as_z3(formula, ctx))
        rec, fmodel = run_query(s, f"witness {key} (exact IEEE float64)")
        out.queries.append(rec)
        if rec["result"] == "sat":
            state = fp.state_of(fmodel)
            if not problem.violated(state):
                raise EncodingBug(f"the exact float64 model {[v.hex() for v in state]} for case {key} violates the "
                                  f"property in Z3's IEEE arithmetic but not in treegen.tree: the encoding is wrong")
            return _refuted(out, state, key, "exact IEEE float64 model")
        if rec["result"] != "unsat":
            out.note = f"Z3 answered unknown on case {key}: {rec.get('reason')}"
            return out
        blocked += 1
        if blocked > MAX_REFINEMENTS:
            out.note = f"more than {MAX_REFINEMENTS} spurious relaxed cases"
            return out
        blocked_case = problem.case(dom, key)
        solver.add(*dom.constraints[n_constraints:])  # any the blocked case's terms added
        n_constraints = len(dom.constraints)
        solver.add(z3.Not(as_z3(blocked_case, ctx)))


def _refuted(out: Outcome, state, key, how) -> Outcome:
    out.verdict, out.state, out.case, out.found_by = "refuted", state, key, how
    return out
