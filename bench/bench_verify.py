"""Time treegen's verification encoding against a direct IEEE encoding of the same sign properties.

    python bench/bench_verify.py [--tree generated/tree.json] [--spec verify/default.toml] [--limit 2]

Both answer the same question for each sign property of the spec; treegen's is linear real arithmetic (the
float32 cast rewritten, the derived feature in a rounding interval), the direct one puts every input and feature in
Z3's float64 theory with a literal float32 cast per split. Prints seconds, rlimit and the ratio side by side.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import z3

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))  # the reference encoding is a test oracle, kept out of the package

from treegen import tree as tree_mod  # noqa: E402
from treegen.verification import spec as spec_mod  # noqa: E402
from oracles import LiteralFPDomain  # noqa: E402
from treegen.verification.encoding import bit_blasting_solver  # noqa: E402
from treegen.verification.properties import problem_for  # noqa: E402
from treegen.verification.query import rlimit_count  # noqa: E402
from treegen.verification.solve import decide  # noqa: E402


def direct(prop, tree) -> tuple[str, float, int]:
    ctx = z3.Context()
    dom = LiteralFPDomain(ctx, tree.inputs, prop.box)
    bad = [nd.id for nd in tree.leaves if not prop.claim.holds(nd.value)]
    violation = z3.Or([z3.And(dom.path(tree, k)) for k in bad]) if bad else z3.BoolVal(False, ctx)
    s = bit_blasting_solver(ctx)
    s.add(*dom.constraints, violation)
    t0 = time.perf_counter()
    r = s.check()
    return str(r), time.perf_counter() - t0, rlimit_count(s)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tree", type=Path, default=ROOT / "generated" / "tree.json")
    p.add_argument("--spec", type=Path, default=ROOT / "verify" / "default.toml")
    p.add_argument("--limit", type=int, default=2, help="sign properties to time (the direct encoding is slow)")
    a = p.parse_args()
    tree = tree_mod.load(a.tree)
    props = [q for q in spec_mod.load_spec(a.spec).properties if q.kind == "sign"][: a.limit]
    print(f"{'property':36} {'treegen s':>10} {'rlimit':>9} {'direct s':>10} {'rlimit':>11} {'ratio':>7}  verdicts")
    for prop in props:
        spec_mod.bind(prop, tree)
        t0 = time.perf_counter()
        out = decide(problem_for(prop, tree), z3.Context())
        ours = time.perf_counter() - t0
        ours_rl = sum(q["rlimit"] for q in out.queries)
        result, theirs, theirs_rl = direct(prop, tree)
        verdict = {"unsat": "proved", "sat": "refuted"}.get(result, result)
        print(f"{prop.name:36} {ours:10.3f} {ours_rl:9d} {theirs:10.3f} {theirs_rl:11d} {theirs / ours:7.1f}  "
              f"{out.verdict}/{verdict}")


if __name__ == "__main__":
    main()
