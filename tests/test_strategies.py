"""The shared strategies draw what they promise: values where float32(v) <= t flips, not just anywhere."""

import math

import numpy as np
from hypothesis import given, settings

from strategies import threshold_and_value


def at_flip(t: float, v: float) -> bool:
    """Whether v is one float64 ulp from changing the answer of float32(v) <= t."""
    if not math.isfinite(v):
        return False
    with np.errstate(all="ignore"):
        here = float(np.float32(v)) <= t
        return any((float(np.float32(math.nextafter(v, d))) <= t) != here for d in (math.inf, -math.inf))


def test_near_threshold_values_land_on_the_rounding_boundary_often():
    seen = []

    @settings(max_examples=1000, deadline=None, database=None)
    @given(threshold_and_value())
    def draw(tv):
        seen.append(at_flip(*tv))

    draw()
    # drawing t and v independently lands on the boundary in 0 of 2000 draws (measured); this strategy in about 9%
    assert sum(seen) >= 0.04 * len(seen), (sum(seen), len(seen))
