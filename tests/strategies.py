"""Hypothesis strategies shared by the tests: values drawn at and around a threshold, where rounding decides."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import strategies as st

FINITE = st.floats(allow_nan=False, allow_infinity=False, width=64)


def _float32_neighbours(t: float) -> list[float]:
    """The float32 values next to t and the float64 midpoints between them: where float32(v) <= t flips."""
    with np.errstate(over="ignore"):
        f = np.float32(t)
        if not np.isfinite(f):
            return []
        down, up = np.nextafter(f, np.float32(-np.inf)), np.nextafter(f, np.float32(np.inf))
    out = [float(f), float(down), float(up)]
    for a, b in ((float(down), float(f)), (float(f), float(up))):
        if math.isfinite(a) and math.isfinite(b):
            mid = a / 2 + b / 2  # exact in float64: the tie float32 rounding breaks to even
            out += [mid, math.nextafter(mid, -math.inf), math.nextafter(mid, math.inf)]
    return out


@st.composite
def threshold_and_value(draw, thresholds=FINITE):
    """(t, v): a threshold and a value at it, a few float64 ulps off it, or at a float32 rounding boundary near it;
    now and then any value at all, so the far side is covered too."""
    t = draw(thresholds)
    near = [t, math.nextafter(t, -math.inf), math.nextafter(t, math.inf), *_float32_neighbours(t)]
    kind = draw(st.integers(0, 9))
    if kind <= 3:  # exactly at t or at a float32 rounding boundary next to it
        return t, draw(st.sampled_from(near))
    if kind <= 7:  # a few float64 ulps around one of those
        v, ulps = draw(st.sampled_from(near)), draw(st.integers(-3, 3))
        for _ in range(abs(ulps)):
            v = math.nextafter(v, math.inf if ulps > 0 else -math.inf)
        return t, v
    if kind == 8:  # anywhere, so the far side is covered too
        return t, draw(FINITE)
    return t, draw(st.sampled_from([math.inf, -math.inf]))
