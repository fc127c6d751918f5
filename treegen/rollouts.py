"""Closed-loop rollouts of any batch policy, and the noisy oracle rollouts that make the distillation data."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from treegen import plant


@dataclass
class Trajectories:
    """E episodes of up to T steps; obs (E, T+1, 4) and act (E, T), NaN after an episode fails."""

    obs: np.ndarray
    act: np.ndarray
    rewards: np.ndarray  # (E,) episode returns
    lengths: np.ndarray  # (E,) steps survived

    def visited_states(self) -> np.ndarray:
        """Every state an action was taken in, (N, 4)."""
        mask = ~np.isnan(self.act)
        return self.obs[:, :-1][mask]


def rollout(policy, episodes: int, steps: int = plant.EPISODE_STEPS, seed: int = 0,
            init_noise: float = plant.RESET_NOISE, action_noise: float = 0.0, labeler=None):
    """Run policy (obs batch -> actions) on `episodes` pendulums seeded seed, seed+1, ...

    With action_noise > 0 the executed action is policy + N(0, sigma) (seeded); with a labeler the clean
    labels labeler(obs) are recorded too and returned as a second value.
    """
    batch = plant.PlantBatch(episodes, init_noise=init_noise)
    obs_t = batch.reset([seed + i for i in range(episodes)])
    rng = np.random.default_rng([seed, 7919])
    obs = np.full((episodes, steps + 1, len(plant.OBS_NAMES)), np.nan)
    act = np.full((episodes, steps), np.nan)
    labels = np.full((episodes, steps), np.nan) if labeler is not None else None
    rewards = np.zeros(episodes)
    lengths = np.zeros(episodes, dtype=np.int64)
    obs[:, 0] = obs_t
    for t in range(steps):
        alive = np.flatnonzero(batch.alive)
        if len(alive) == 0:
            break
        u = np.zeros(episodes)
        u[alive] = policy(obs_t[alive])
        act[alive, t] = u[alive]
        if labels is not None:
            labels[alive, t] = u[alive] if labeler is policy else labeler(obs_t[alive])
        if action_noise > 0:
            u = u + rng.normal(0.0, action_noise, size=episodes)
        obs_t, r = batch.step(u)
        rewards += r
        lengths[alive] += 1
        obs[alive, t + 1] = obs_t[alive]
    traj = Trajectories(obs, act, rewards, lengths)
    return (traj, labels) if labeler is not None else traj


def noisy_oracle(teacher_act, episodes: int, steps: int, sigma: float, seed: int,
                 init_noise: float = plant.RESET_NOISE, emphasis_seconds: float = 2.0, emphasis_weight: float = 3.0):
    """States visited while executing teacher + N(0, sigma), labelled with the clean teacher action.

    Returns (states (N,4), labels (N,), weights (N,)); the first emphasis_seconds of each episode weigh more.
    """
    traj, labels = rollout(teacher_act, episodes, steps, seed, init_noise, action_noise=sigma, labeler=teacher_act)
    mask = ~np.isnan(traj.act)
    states = traj.obs[:, :-1][mask]
    y = labels[mask]
    t_index = np.broadcast_to(np.arange(steps), traj.act.shape)[mask]
    early = t_index * plant.CONTROL_PERIOD < emphasis_seconds
    weights = np.where(early, emphasis_weight, 1.0)
    return states, y, weights
