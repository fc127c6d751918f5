"""Running one Z3 query and recording it: verdict, seconds, Z3's rlimit count, the SMT-LIB2 text and its hash."""

from __future__ import annotations

import hashlib
import time

import z3


def rlimit_count(solver) -> int:
    st = solver.statistics()
    for k in st.keys():
        if k == "rlimit count":
            return int(st.get_key_value(k))
    return 0


BUDGET_REASON = "budget"  # reason_unknown of a query stopped by the property's time budget
RLIMIT_BASE = 50_000_000  # Z3 resource units any query may spend (about 10-20 s of solving on a 2-core machine)
RLIMIT_PER_NODE = 200_000  # and this many more per node of the programs it is about


def rlimit_budget(nodes: int) -> int:
    """The resource budget of one query about programs with this many nodes in all: it grows with the tree, so a
    deep tree's queries are not cut off by a limit sized for a small one (the time budget still bounds them)."""
    return RLIMIT_BASE + RLIMIT_PER_NODE * max(0, int(nodes))


def run_query(solver, role: str, deadline: float | None = None, assumptions=(),
              rlimit: int | None = None) -> tuple[dict, z3.ModelRef | None]:
    """Check one query; the record carries its verdict, seconds, Z3's rlimit count and the SMT-LIB2 text's hash.

    deadline (time.perf_counter() seconds): the query gets what is left of it as Z3's timeout; past it, the
    record says unknown with reason 'budget' without asking Z3."""
    smt2 = solver.to_smt2()
    record = {"role": role, "smt2_sha256": hashlib.sha256(smt2.encode()).hexdigest(), "smt2": smt2}
    if assumptions:
        record["assumptions"] = [str(a) for a in assumptions]
    if deadline is not None:
        left = deadline - time.perf_counter()
        if left <= 0:
            record.update(result="unknown", seconds=0.0, rlimit=0, reason=BUDGET_REASON)
            return record, None
        solver.set("timeout", max(1, int(left * 1000)))
    before = rlimit_count(solver)
    if rlimit is not None:
        solver.set("rlimit", int(rlimit))  # Z3 counts the limit per check (measured: a second check gets it anew)
        record["rlimit_budget"] = int(rlimit)
    t0 = time.perf_counter()
    result = solver.check(*assumptions)
    seconds = time.perf_counter() - t0
    record.update(result=str(result), seconds=round(seconds, 6), rlimit=rlimit_count(solver) - before)
    if result == z3.unknown:
        reason = solver.reason_unknown()
        over = deadline is not None and time.perf_counter() >= deadline - 0.005
        spent = rlimit is not None and record["rlimit"] >= int(rlimit)
        record["reason"] = BUDGET_REASON if over or spent or reason in ("timeout", "canceled") else reason
        if record["reason"] == BUDGET_REASON:
            record["limit"] = "rlimit" if spent and not over else "time"
    return record, (solver.model() if result == z3.sat else None)
