"""Derived features are data: named linear combinations of the observation, evaluated by treegen.tree."""

from __future__ import annotations

import numpy as np

from treegen import plant
from treegen.tree import Feature

DEFAULT_KD = 0.2  # s: chosen from the teacher's own linear fit (`treegen teacher suggest-kd`) and the sweep in docs/RESULTS.md
FEATURE_SETS = ("raw", "pole_urgency", "teacher_projection")


def raw_features() -> list[Feature]:
    return [Feature(name, ((i, 1.0),)) for i, name in enumerate(plant.OBS_NAMES)]


def pole_urgency(kd: float = DEFAULT_KD) -> Feature:
    """theta + Kd * theta_dot: a PD-style switching surface the tree can split on in one test."""
    return Feature("pole_urgency", ((plant.OBS_NAMES.index("theta"), 1.0), (plant.OBS_NAMES.index("theta_dot"), float(kd))))


def linear_fit(states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares w, b with actions ~ states @ w + b."""
    a = np.column_stack([states, np.ones(len(states))])
    sol, *_ = np.linalg.lstsq(a, actions, rcond=None)
    return sol[:-1], float(sol[-1])


def kd_from_weights(w: np.ndarray) -> float:
    return float(w[plant.OBS_NAMES.index("theta_dot")] / w[plant.OBS_NAMES.index("theta")])


def teacher_linear_fit(teacher, sigma: float = 0.5, seed: int = 0, episodes: int = 40, steps: int = 500):
    """The teacher's least-squares law on its noisy-oracle states: (w, b, suggested Kd, samples)."""
    from treegen.rollouts import noisy_oracle

    states, labels, _ = noisy_oracle(teacher.act, episodes, steps, sigma, seed=seed)
    w, b = linear_fit(states, labels)
    return w, b, kd_from_weights(w), len(states)


def teacher_projection(states: np.ndarray, actions: np.ndarray) -> Feature:
    """The teacher's least-squares linear law w.s + b, as one feature."""
    w, b = linear_fit(states, actions)
    return Feature("teacher_projection", tuple((i, float(c)) for i, c in enumerate(w) if c != 0.0), float(b))


def build(kind: str, kd: float = DEFAULT_KD, states=None, actions=None) -> list[Feature]:
    """The feature list for a named set; teacher_projection needs labelled states to fit on."""
    if kind == "raw":
        return raw_features()
    if kind == "pole_urgency":
        return raw_features() + [pole_urgency(kd)]
    if kind == "teacher_projection":
        if states is None or actions is None:
            raise ValueError("teacher_projection needs states and teacher actions to fit")
        return raw_features() + [teacher_projection(states, actions)]
    raise ValueError(f"unknown feature set {kind!r}; choose one of {', '.join(FEATURE_SETS)}")
