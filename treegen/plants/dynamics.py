"""A plant's update equations as data, and what a certificate of the plant rests on (`Certify`).

Each analytic plant writes Gymnasium's `step` once, as `step(state, action, ops)`, in terms of `ops`: `FloatOps`
(float64 numpy arrays, rounding where Gymnasium rounds, checked bit for bit against env.step) or the
certifier's outward-rounded intervals (treegen.certify.arith.IntervalOps), which enclose every float it computes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class Dynamics:
    """x+ = step(x, a): the state Gymnasium keeps, its observation, its range and what a proof on it rests on."""

    state_names: tuple[str, ...]
    step: Callable  # (state tuple, action, ops) -> state tuple; action: a float (box) or an index (discrete)
    observe: Callable  # (state tuple, ops) -> observation tuple, as the policy sees it (float32 rounded)
    state_low: tuple[float, ...]  # the range a certificate's sets must stay in (Gymnasium's clipping, its limits)
    state_high: tuple[float, ...]
    reset_low: tuple[float, ...]  # the reset distribution's box, in state coordinates
    reset_high: tuple[float, ...]
    integrator: str  # "explicit Euler", "RK4 (one step of dt)", ...
    source: str  # the Gymnasium file the equations are written from
    periodic: tuple[float, ...] = ()  # per state: the period of an angle that sets compare modulo it, 0 for none
    obs_state: tuple[int, ...] = ()  # per observation entry: the state index it is float32(state[i]) of, -1 if not
    rests_on: str = ("analytic equations written from Gymnasium's source, evaluated in outward-rounded interval "
                     "arithmetic (np.sin and np.cos taken to be within 2 ulp of the exact values)")

    @property
    def dim(self) -> int:
        return len(self.state_names)

    def period(self, i: int) -> float:
        return self.periodic[i] if self.periodic else 0.0

    def float_step(self, states, actions) -> np.ndarray:
        """Rows of float64 states and their actions -> the successor rows, as env.step computes them."""
        S = np.atleast_2d(np.asarray(states, dtype=np.float64))
        out = self.step(tuple(S[:, j] for j in range(S.shape[1])), np.asarray(actions).reshape(-1), FLOAT)
        return np.column_stack([np.broadcast_to(np.asarray(v, dtype=np.float64), (len(S),)) for v in out])

    def float_observe(self, states) -> np.ndarray:
        S = np.atleast_2d(np.asarray(states, dtype=np.float64))
        out = self.observe(tuple(S[:, j] for j in range(S.shape[1])), FLOAT)
        return np.column_stack([np.broadcast_to(np.asarray(v, dtype=np.float64), (len(S),)) for v in out])


@dataclass(frozen=True)
class Linearisation:
    """A MuJoCo plant's state (qpos then qvel) near its rest state, and the affine stand-in for its observation,
    obs ~ obs_matrix @ x + obs_offset, that a certificate on its linearisation (W sampled) reads."""

    state_names: tuple[str, ...]
    state_low: tuple[float, ...]  # the range a spec's boxes must lie in (inside the stand-in's validity)
    state_high: tuple[float, ...]
    obs_matrix: tuple[tuple[float, ...], ...]  # (observation entries, states)
    obs_offset: tuple[float, ...]
    state_bound: tuple[float, ...]  # |x_i| <= bound_i over every set the certifier reasons on (its rounding bounds)
    note: str  # what the stand-in reads differently from the plant, for every report

    def __post_init__(self):
        d = len(self.state_names)
        if not (len(self.state_low) == len(self.state_high) == len(self.state_bound) == d
                and all(len(row) == d for row in self.obs_matrix) and len(self.obs_offset) == len(self.obs_matrix)):
            raise ValueError("a linearisation needs one low, high and bound per state, and one row and offset per "
                             "observation entry with one coefficient per state")


EQUATIONS, MUJOCO, LINEARISED, NONE = "equations", "mujoco", "linearised", "none"
CERTIFY_KINDS = (EQUATIONS, MUJOCO, LINEARISED, NONE)


@dataclass(frozen=True)
class Certify:
    """What a certificate of the plant rests on: its analytic equations (Plant.dynamics, W proved), MuJoCo's model
    read as the cart-pole's equations (certify/dynamics.py, W proved), a linearisation with W sampled, or none."""

    kind: str  # one of CERTIFY_KINDS
    linearisation: Linearisation | None = None  # kind "linearised"
    reason: str = ""  # kind "none": why no certificate can rest on anything

    def __post_init__(self):
        if self.kind not in CERTIFY_KINDS:
            raise ValueError(f"certify kind {self.kind!r}: choose {', '.join(CERTIFY_KINDS)}")
        if (self.kind == LINEARISED) != (self.linearisation is not None):
            raise ValueError("a linearisation goes with certify kind \"linearised\", and only with it")
        if (self.kind == NONE) != bool(self.reason):
            raise ValueError("certify kind \"none\" needs its reason, and only it has one")


class FloatOps:
    """float64 numpy arithmetic, with float32 rounding where Gymnasium's dtypes round."""

    interval = False

    def __init__(self, state_f32: bool = True):
        self.state_f32 = state_f32  # a float32 state (after a step) or the float64 one reset() leaves

    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)

    @staticmethod
    def sq(x):
        return x * x

    @staticmethod
    def f32(x):
        return np.asarray(x, dtype=np.float64).astype(np.float32).astype(np.float64)

    def state32(self, x):
        """A product of a state entry computed in the state's own dtype (float32 after a step)."""
        return self.f32(x) if self.state_f32 else x

    @staticmethod
    def clip(x, lo, hi):
        return np.clip(x, lo, hi)

    @staticmethod
    def gt(x, c):
        return np.asarray(x) > c

    @staticmethod
    def lt(x, c):
        return np.asarray(x) < c

    @staticmethod
    def eq(x, c):
        return np.asarray(x) == c

    @staticmethod
    def both(a, b):
        return a & b

    @staticmethod
    def not_(a):
        return ~a

    @staticmethod
    def select(cond, a, b):
        return np.where(cond, a, b)

    @staticmethod
    def wrap(x, m, M):
        """Gymnasium's acrobot wrap(): subtract or add M - m until m <= x <= M."""
        x = np.array(x, dtype=np.float64)
        diff = M - m
        while np.any(x > M):
            x = np.where(x > M, x - diff, x)
        while np.any(x < m):
            x = np.where(x < m, x + diff, x)
        return x

    @staticmethod
    def choose(index, options):
        """options[index] for a discrete action index (array)."""
        return np.asarray(options, dtype=np.float64)[np.asarray(index, dtype=np.int64)]


FLOAT = FloatOps()
