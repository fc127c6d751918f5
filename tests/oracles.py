"""Test oracles: slow, obviously-right references the fast code is checked against (never shipped in the package)."""

from __future__ import annotations

import z3

from treegen.verification.encoding import FPDomain
from treegen.tree import Feature


class LiteralFPDomain(FPDomain):
    """The reference encoding (slow; for cross-checks and bench/): every split as written, float32(v) <= t."""

    def split(self, feature: Feature, threshold: float, missing_left: bool):
        v = self.feature(feature)
        as32 = z3.fpToFP(self.rne, z3.fpToFP(self.rne, v, z3.Float32(self.ctx), self.ctx), self.sort, self.ctx)
        left = z3.If(z3.fpIsNaN(v, self.ctx), z3.BoolVal(missing_left, self.ctx),
                     z3.fpLEQ(as32, self.val(threshold), self.ctx))
        return left, z3.Not(left)
