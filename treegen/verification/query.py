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


def run_query(solver, role: str) -> tuple[dict, z3.ModelRef | None]:
    """Check one query; the record carries its verdict, seconds, Z3's rlimit count and the SMT-LIB2 text's hash."""
    smt2 = solver.to_smt2()
    before = rlimit_count(solver)
    t0 = time.perf_counter()
    result = solver.check()
    seconds = time.perf_counter() - t0
    record = {"role": role, "result": str(result), "seconds": round(seconds, 6),
              "rlimit": rlimit_count(solver) - before, "smt2_sha256": hashlib.sha256(smt2.encode()).hexdigest(),
              "smt2": smt2}
    if result == z3.unknown:
        record["reason"] = solver.reason_unknown()
    return record, (solver.model() if result == z3.sat else None)
