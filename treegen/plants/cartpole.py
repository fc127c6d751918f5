"""Gymnasium CartPole-v1: balance a pole on a cart by pushing left or right."""

import numpy as np

import math

from treegen.plants.anchors import ITER_CLASSIC
from treegen.plants.base import Anchor, Feature, PerturbationAxis, Plant, Signal, discrete_action
from treegen.plants.dynamics import Dynamics

THETA_LIMIT = 12 * 2 * math.pi / 360  # rad, as Gymnasium writes it
X_LIMIT = 2.4
# gymnasium/envs/classic_control/cartpole.py
GRAVITY, MASSCART, MASSPOLE, LENGTH, FORCE_MAG, TAU = 9.8, 1.0, 0.1, 0.5, 10.0, 0.02
TOTAL_MASS = MASSPOLE + MASSCART
POLEMASS_LENGTH = MASSPOLE * LENGTH


def step(state, action, ops):
    """CartPoleEnv.step with kinematics_integrator "euler": every entry advanced from the old state."""
    x, x_dot, theta, theta_dot = state
    force = ops.choose(action, (-FORCE_MAG, FORCE_MAG))  # action 1 pushes right
    costheta = ops.cos(theta)
    sintheta = ops.sin(theta)
    temp = (force + POLEMASS_LENGTH * ops.sq(theta_dot) * sintheta) / TOTAL_MASS
    thetaacc = (GRAVITY * sintheta - costheta * temp) / (
        LENGTH * (4.0 / 3.0 - MASSPOLE * ops.sq(costheta) / TOTAL_MASS))
    xacc = temp - POLEMASS_LENGTH * thetaacc * costheta / TOTAL_MASS
    return (x + TAU * x_dot, x_dot + TAU * xacc, theta + TAU * theta_dot, theta_dot + TAU * thetaacc)


def observe(state, ops):
    return tuple(ops.f32(v) for v in state)


DYNAMICS = Dynamics(
    state_names=("x", "x_dot", "theta", "theta_dot"), step=step, observe=observe,
    state_low=(-X_LIMIT, -1e3, -THETA_LIMIT, -1e3), state_high=(X_LIMIT, 1e3, THETA_LIMIT, 1e3),
    reset_low=(-0.05,) * 4, reset_high=(0.05,) * 4, integrator="explicit Euler, tau 0.02",
    source="gymnasium/envs/classic_control/cartpole.py", periodic=(0.0,) * 4, obs_state=(0, 1, 2, 3))


def _terminated(obs: np.ndarray) -> np.ndarray:
    return (obs[:, 0] < -X_LIMIT) | (obs[:, 0] > X_LIMIT) | (obs[:, 2] < -THETA_LIMIT) | (obs[:, 2] > THETA_LIMIT)


def _observe(env) -> np.ndarray:
    return np.array(env.state, dtype=np.float32)


PLANT = Plant(
    id="CartPole-v1",
    env_id="CartPole-v1",
    engine="gymnasium",
    observation=(
        Signal("x", "m", -2.4, 2.4, "cart position"),
        Signal("x_dot", "m/s", -3.0, 3.0, "cart velocity"),
        Signal("theta", "rad", -THETA_LIMIT, THETA_LIMIT, "pole angle from upright"),
        Signal("theta_dot", "rad/s", -3.5, 3.5, "pole angular velocity"),
    ),
    action=discrete_action("push", "left", "right"),
    control_period=0.02,
    episode_steps=500,
    reward_threshold=475.0,
    reset_low=(-0.05,) * 4,
    reset_high=(0.05,) * 4,
    failure="|x| > 2.4 m or |theta| > 12 degrees",
    terminated=_terminated,
    perturbations=(
        PerturbationAxis("push", "kick", "rad/s", (0.2, 0.5, 1.0, 1.5), target="theta_dot"),
        PerturbationAxis("sensor_noise", "sensor_noise", "", (0.005, 0.01, 0.02, 0.05)),
    ),
    features=(
        Feature("pole_urgency", (("theta", 1.0), ("theta_dot", 0.5)),
                why="theta + Kd*theta_dot: which way the pole is about to fall"),
    ),
    dynamics=DYNAMICS,
    specs=(("certify", "certify-cartpole.toml"),),
    # at most 4 leaves (the target) of constant class leaves over the plant's features (pole_urgency among
    # them); 5% random actions: at 20% the DQN teacher's tree returned 490.9 (95 of 100 episodes at 475 or more), at
    # 5% 500 on all 100 (seeds 30,000,000..); DAgger over whole episodes until a validation round never fails
    recipe=(("features", "plant"), ("max_depth", 2), ("leaves", "constant"), ("sigma", 0.05),
            ("rollout_episodes", 40), ("rollout_steps", 500), ("dagger_iters", 8), ("validation_episodes", 50)),
    reset_noise=0.05,
    reset_width_options=("low", "high"),
    kick_state=(("theta_dot", 3),),  # env.state = [x, x_dot, theta, theta_dot]
    gym_observe=_observe,
    anchors=(ITER_CLASSIC, Anchor(
        "VIPER", "a provably stable tree equal in reward to its DNN oracle (no number in the abstract)",
        "Bastani, Pu, Solar-Lezama, Verifiable Reinforcement Learning via Policy Extraction, NeurIPS 2018, "
        "arXiv:1805.08328")),
    zoo="rl-zoo3 2.9.2 hyperparams/ars.yml (sb3-contrib), dqn.yml, ppo.yml, entries CartPole-v1",
    hyperparams={
        "ars": {"policy": "LinearPolicy", "n_envs": 1, "n_timesteps": 50_000, "n_delta": 2},
        "dqn": {"n_timesteps": 50_000, "learning_rate": 2.3e-3, "batch_size": 64, "buffer_size": 100_000,
                "learning_starts": 1000, "gamma": 0.99, "target_update_interval": 10, "train_freq": 256,
                "gradient_steps": 128, "exploration_fraction": 0.16, "exploration_final_eps": 0.04,
                "policy_kwargs": {"net_arch": [256, 256]}},
        "ppo": {"n_envs": 8, "n_timesteps": 100_000, "n_steps": 32, "batch_size": 256, "gae_lambda": 0.8,
                "gamma": 0.98, "n_epochs": 20, "ent_coef": 0.0, "learning_rate": "lin_0.001", "clip_range": "lin_0.2"},
    },
)
