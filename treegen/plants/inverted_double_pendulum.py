"""MuJoCo InvertedDoublePendulum-v5: two poles on a cart, balanced by one force."""

import math

import numpy as np

from treegen.plants.anchors import ICCT_NUMBER
from treegen.plants.base import Anchor, Feature, MujocoSteps, PerturbationAxis, Plant, Signal, box_action
from treegen.plants.dynamics import LINEARISED, Certify, Linearisation

POLE_LENGTH = 0.6  # m, each pole (the model's geoms)


def _tip_height(obs: np.ndarray) -> np.ndarray:
    """The tip site's height from the observation: l*cos(t1) + l*cos(t1 + t2), as MuJoCo places it."""
    s1, s2, c1, c2 = obs[:, 1], obs[:, 2], obs[:, 3], obs[:, 4]
    return POLE_LENGTH * c1 + POLE_LENGTH * (c1 * c2 - s1 * s2)


def _terminated(obs: np.ndarray) -> np.ndarray:
    return _tip_height(obs) <= 1.0


def _observe(s: dict) -> np.ndarray:
    qpos, qvel = s["qpos"], s["qvel"]
    return np.concatenate([qpos[:, :1], np.sin(qpos[:, 1:]), np.cos(qpos[:, 1:]), np.clip(qvel, -10, 10),
                           np.clip(s["qfrc_constraint"], -10, 10)[:, :1]], axis=1)


def _step_terminated(s: dict, env) -> np.ndarray:
    return s["site_xpos"][:, 2] <= 1  # the tip site's y


def _reward(s: dict, action: np.ndarray, terminated: np.ndarray, env) -> np.ndarray:
    x, y = s["site_xpos"][:, 0], s["site_xpos"][:, 2]
    v1, v2 = s["qvel"][:, 1], s["qvel"][:, 2]
    dist_penalty = 0.01 * x**2 + (y - 2) ** 2
    vel_penalty = 1e-3 * v1**2 + 5e-3 * v2**2
    alive_bonus = env._healthy_reward * (~terminated).astype(np.int64)
    return alive_bonus - dist_penalty - vel_penalty


def _stand_in() -> Linearisation:
    """The observation near upright as an affine map of the state (x, theta1, theta2, then their rates)."""
    # observation: x, sin t1, sin t2, cos t1, cos t2, x_dot, t1_dot, t2_dot, constraint force
    M = np.zeros((9, 6))
    for obs_i, state_i in ((0, 0), (1, 1), (2, 2), (5, 3), (6, 4), (7, 5)):
        M[obs_i, state_i] = 1.0
    high = (0.9, 0.5, 0.5, 5.0, 5.0, 5.0)
    return Linearisation(("x", "theta1", "theta2", "x_dot", "theta1_dot", "theta2_dot"), tuple(-h for h in high),
                         high, tuple(tuple(row) for row in M), (0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0),
                         (1.0, math.pi / 2, math.pi / 2, 10.0, 10.0, 10.0),
                         "sin(theta) read as theta, cos(theta) as 1 and the cart's constraint force as 0")


PLANT = Plant(
    id="InvertedDoublePendulum-v5",
    env_id="InvertedDoublePendulum-v5",
    engine="mujoco",
    observation=(
        Signal("x", "m", -1.0, 1.0, "cart position"),
        Signal("sin_theta1", "", -1.0, 1.0, "sine of the first pole's angle"),
        Signal("sin_theta2", "", -1.0, 1.0, "sine of the second pole's angle, relative to the first"),
        Signal("cos_theta1", "", -1.0, 1.0),
        Signal("cos_theta2", "", -1.0, 1.0),
        Signal("x_dot", "m/s", -10.0, 10.0, "cart velocity (clipped to +-10)"),
        Signal("theta1_dot", "rad/s", -10.0, 10.0, "clipped to +-10"),
        Signal("theta2_dot", "rad/s", -10.0, 10.0, "clipped to +-10"),
        Signal("constraint_force", "N", -10.0, 10.0, "the cart's constraint force, clipped to +-10"),
    ),
    action=box_action(("force", "", -1.0, 1.0)),  # gear 500
    control_period=0.05,
    episode_steps=1000,
    reward_threshold=9100.0,
    # qpos uniform +-0.1, qvel normal with sigma 0.1: the box holds qpos's range and 3 sigma of qvel
    reset_low=(-0.1, -0.1, -0.1, 0.995, 0.995, -0.3, -0.3, -0.3, -10.0),
    reset_high=(0.1, 0.1, 0.1, 1.0, 1.0, 0.3, 0.3, 0.3, 10.0),
    failure="the tip's height y <= 1 m, or a non-finite observation",
    terminated=_terminated,
    perturbations=(
        PerturbationAxis("push", "kick", "rad/s", (0.2, 0.5, 1.0, 2.0), target="hinge"),
        PerturbationAxis("sensor_noise", "sensor_noise", "", (0.005, 0.01, 0.02, 0.05)),
        PerturbationAxis("pole_mass", "model", "x", (1.5, 2, 3), target="pole", field="body_mass"),
        PerturbationAxis("gear", "model", "x", (0.8, 0.6, 0.4), target="slide", field="actuator_gear"),
    ),
    mujoco=MujocoSteps(_observe, _reward, _step_terminated, fields=("qfrc_constraint", "site_xpos"), reset_qvel="normal"),
    reset_noise=0.1,
    success="survive",
    plot_signals=("x", "sin_theta1", "sin_theta2", "theta1_dot", "theta2_dot"),
    features=(
        Feature("pole_urgency", (("sin_theta1", 1.0), ("sin_theta2", 1.0), ("theta1_dot", 0.1), ("theta2_dot", 0.1)),
                why="the upper pole's lean (theta1 + theta2, small angles) plus Kd 0.1 s times its rate: which way "
                    "the pair is about to fall, the balancing plants' switching surface"),
    ),
    # target 16 leaves: depth 4 with a ridge law per leaf, split on the raw state and pole_urgency
    recipe=(("features", "plant"), ("max_depth", 4), ("leaves", "affine"), ("sigma", 0.1), ("rollout_episodes", 20),
            ("rollout_steps", 1000), ("dagger_iters", 4), ("validation_episodes", 10)),
    specs=(("verify", "inverted_double_pendulum.toml"), ("certify", "certify-idp.toml")),  # sampled W, not proved
    certify=Certify(LINEARISED, _stand_in()),
    anchors=(Anchor("ICCT", ICCT_NUMBER, "Paleja et al., arXiv:2311.10041, 2023"),),
    zoo="rl-zoo3 2.9.2 hyperparams/ppo.yml InvertedDoublePendulum-v2"
        " (its only entry here; sac and td3 take SB3 defaults and need --steps)",
    hyperparams={
        "ppo": {"normalize": True, "n_envs": 1, "n_timesteps": 1_000_000, "batch_size": 512, "n_steps": 128,
                "gamma": 0.98, "learning_rate": 0.000155454, "ent_coef": 1.05057e-06, "clip_range": 0.4,
                "n_epochs": 10, "gae_lambda": 0.8, "max_grad_norm": 0.5, "vf_coef": 0.695929},
    },
)
