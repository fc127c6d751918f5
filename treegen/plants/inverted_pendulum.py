"""MuJoCo InvertedPendulum-v5: a cart-pole balanced upright by one force; the default plant."""

import numpy as np

from treegen.plants.anchors import ICCT_NUMBER
from treegen.plants.base import Anchor, Feature, MujocoSteps, PerturbationAxis, Plant, Signal, box_action
from treegen.plants.dynamics import MUJOCO, Certify

THETA_LIMIT = 0.2  # rad: Gymnasium terminates beyond it
RESET_NOISE = 0.01  # qpos and qvel uniform in +-0.01


def _terminated(obs: np.ndarray) -> np.ndarray:
    return np.abs(obs[:, 1]) > THETA_LIMIT


def _observe(s: dict) -> np.ndarray:
    return np.concatenate([s["qpos"], s["qvel"]], axis=1)


def _step_terminated(s: dict, env) -> np.ndarray:
    obs = s["obs"]
    return ~np.isfinite(obs).all(axis=1) | (np.abs(obs[:, 1]) > THETA_LIMIT)


def _reward(s: dict, action: np.ndarray, terminated: np.ndarray, env) -> np.ndarray:
    return (~terminated).astype(np.float64)  # int(not terminated)


PLANT = Plant(
    id="InvertedPendulum-v5",
    env_id="InvertedPendulum-v5",
    engine="mujoco",
    observation=(
        Signal("x", "m", -1.0, 1.0, "cart position"),
        Signal("theta", "rad", -THETA_LIMIT, THETA_LIMIT, "pole angle from upright, positive toward +x"),
        Signal("x_dot", "m/s", -2.0, 2.0, "cart velocity"),
        Signal("theta_dot", "rad/s", -3.0, 3.0, "pole angular velocity"),
    ),
    # u is the actuator's control; the gear of 100 puts 100*u N on the cart
    action=box_action(("force", "N", -3.0, 3.0)),
    control_period=0.04,  # frame_skip 2 x timestep 0.02
    episode_steps=1000,
    reward_threshold=950.0,
    reset_low=(-RESET_NOISE,) * 4,
    reset_high=(RESET_NOISE,) * 4,
    failure="|theta| > 0.2 rad, or a non-finite observation",
    terminated=_terminated,
    # the ladders `treegen robustness` runs (after the nominal level), with its descriptions
    perturbations=(
        PerturbationAxis("push", "kick", "rad/s", (0.2, 0.4, 0.6, 0.8, 1.0, 1.5, 2.0, 2.5), target="hinge",
                         description="kick added to theta_dot at each push step, +p then -p (odd episodes: -p then +p)"),
        PerturbationAxis("sensor_noise", "sensor_noise", "sigma", (0.005, 0.01, 0.02, 0.04, 0.06, 0.08, 0.1),
                         description="std of Gaussian noise on every observed entry; failure uses the true state"),
        PerturbationAxis("reset_width", "reset_width", "", (0.03, 0.05, 0.1, 0.15, 0.17, 0.19),
                         description="half-width of the uniform reset of qpos and qvel"),
        PerturbationAxis("pole_mass", "model", "x", (2.0, 3.0, 5.0, 8.0, 12.0), target="pole", field="body_mass",
                         description="pole mass and inertia multiplier"),
        PerturbationAxis("gear", "model", "x", (0.6, 0.4, 0.3, 0.2, 0.1), target="slide", field="actuator_gear",
                         description="actuator gear multiplier (force per unit action)"),
        PerturbationAxis("cart_damping", "model", "x", (5.0, 20.0, 100.0), target="slider", field="dof_damping",
                         description="cart (slider) damping multiplier"),
    ),
    features=(
        Feature("pole_urgency", (("theta", 1.0), ("theta_dot", 0.2)),
                why="theta + Kd*theta_dot: the PD switching surface of balancing, one test instead of two"),
    ),
    specs=(("verify", "default.toml"), ("certify", "certify-default.toml")),
    recipe=(("max_depth", 2), ("leaves", "affine"), ("features", "pole_urgency")),
    mujoco=MujocoSteps(_observe, _reward, _step_terminated),
    certify=Certify(MUJOCO),  # certify/dynamics.py: the cart-pole's equations read from its MjModel, W proved
    reset_noise=RESET_NOISE,
    success="survive",
    excursions=("theta", "x"),
    anchors=(Anchor("ICCT", ICCT_NUMBER, "Paleja et al., Interpretable Reinforcement Learning for Robotics and "
                                       "Continuous Control, arXiv:2311.10041, 2023"),),
    zoo="rl-zoo3 2.9.2 hyperparams/ppo.yml InvertedPendulum-v2"
        " (its only entry here; sac and td3 take SB3 defaults and need --steps)",
    hyperparams={
        "ppo": {"normalize": True, "n_envs": 1, "n_timesteps": 1_000_000, "batch_size": 64, "n_steps": 32,
                "gamma": 0.999, "learning_rate": 0.000222425, "ent_coef": 1.37976e-07, "clip_range": 0.4,
                "n_epochs": 5, "gae_lambda": 0.9, "max_grad_norm": 0.3, "vf_coef": 0.19816},
    },
)
