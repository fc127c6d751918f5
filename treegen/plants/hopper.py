"""MuJoCo Hopper-v5: a one-legged hopper, three joint torques, rewarded for hopping forward while healthy."""

import numpy as np

from treegen.plants.base import MujocoSteps, PerturbationAxis, Plant, Signal, box_action
from treegen.plants.dynamics import NONE, Certify


def _terminated(obs: np.ndarray) -> np.ndarray:
    """Gymnasium's unhealthy rule: z <= 0.7, |angle| >= 0.2, or any state entry past +-100 (obs[1:] here)."""
    z, angle = obs[:, 0], obs[:, 1]
    healthy = (np.abs(obs[:, 1:]) < 100.0).all(axis=1) & (z > 0.7) & (angle > -0.2) & (angle < 0.2)
    return ~healthy


def _observe(s: dict) -> np.ndarray:
    return np.concatenate([s["qpos"][:, 1:], np.clip(s["qvel"], -10, 10)], axis=1)


def _healthy(s: dict, env) -> np.ndarray:
    """Gymnasium's is_healthy over rows: the state past rootx and rootz, z and the torso angle in range."""
    qpos = s["qpos"]
    z, angle = qpos[:, 1], qpos[:, 2]
    state = np.concatenate([qpos, s["qvel"]], axis=1)[:, 2:]
    min_state, max_state = env._healthy_state_range
    min_z, max_z = env._healthy_z_range
    min_angle, max_angle = env._healthy_angle_range
    healthy_state = np.all(np.logical_and(min_state < state, state < max_state), axis=1)
    return healthy_state & (min_z < z) & (z < max_z) & (min_angle < angle) & (angle < max_angle)


def _step_terminated(s: dict, env) -> np.ndarray:
    s["healthy"] = _healthy(s, env)  # the reward's healthy bonus reads it again
    return ~s["healthy"] & bool(env._terminate_when_unhealthy)


def _reward(s: dict, action: np.ndarray, terminated: np.ndarray, env) -> np.ndarray:
    x_velocity = (s["qpos"][:, 0] - s["qpos_before"][:, 0]) / env.dt
    forward_reward = env._forward_reward_weight * x_velocity
    healthy_reward = s["healthy"] * env._healthy_reward
    ctrl_cost = env._ctrl_cost_weight * np.sum(np.square(action), axis=1)
    return forward_reward + healthy_reward - ctrl_cost


PLANT = Plant(
    id="Hopper-v5",
    env_id="Hopper-v5",
    engine="mujoco",
    observation=(
        Signal("z", "m", 0.7, 1.6, "torso height"),
        Signal("torso_angle", "rad", -0.2, 0.2),
        Signal("thigh_angle", "rad", -2.6, 0.0),
        Signal("leg_angle", "rad", -2.6, 0.0),
        Signal("foot_angle", "rad", -0.8, 0.8),
        Signal("vx", "m/s", -10.0, 10.0, "clipped to +-10"),
        Signal("vz", "m/s", -10.0, 10.0),
        Signal("torso_angular_velocity", "rad/s", -10.0, 10.0),
        Signal("thigh_angular_velocity", "rad/s", -10.0, 10.0),
        Signal("leg_angular_velocity", "rad/s", -10.0, 10.0),
        Signal("foot_angular_velocity", "rad/s", -10.0, 10.0),
    ),
    action=box_action(("torque_thigh", "", -1.0, 1.0), ("torque_leg", "", -1.0, 1.0),
                      ("torque_foot", "", -1.0, 1.0)),  # gear 200 each
    control_period=0.008,
    episode_steps=1000,
    reward_threshold=3800.0,
    reset_low=(1.25 - 0.005, -0.005, -0.005, -0.005, -0.005) + (-0.005,) * 6,
    reset_high=(1.25 + 0.005, 0.005, 0.005, 0.005, 0.005) + (0.005,) * 6,
    failure="unhealthy: z <= 0.7, |torso_angle| >= 0.2, or a state entry past +-100",
    terminated=_terminated,
    perturbations=(
        PerturbationAxis("push", "kick", "m/s", (0.5, 1.0, 2.0), target="rootx"),
        PerturbationAxis("sensor_noise", "sensor_noise", "", (0.01, 0.02, 0.05)),
        PerturbationAxis("torso_mass", "model", "x", (1.2, 1.5, 2.0), target="torso", field="body_mass"),
    ),
    mujoco=MujocoSteps(_observe, _reward, _step_terminated),
    certify=Certify(NONE, reason="its dynamics switch with the foot's ground contact, so no one linearisation holds "
                                 "near any state"),
    reset_noise=5e-3,
    success="return",
    plot_signals=("z", "torso_angle", "thigh_angle", "leg_angle", "foot_angle", "vx"),
    # target 32 leaves; 4 suffice: one partition shared by the three torques with a ridge law each per leaf, from
    # the clipped linear ARS teacher (on the validation seeds: depth 2, 2611.1; depth 5, 2562.4; teacher 2546.3)
    recipe=(("features", "raw"), ("max_depth", 2), ("leaves", "affine"), ("sigma", 0.1), ("rollout_episodes", 20),
            ("rollout_steps", 1000), ("dagger_iters", 4), ("validation_episodes", 10)),
    zoo="rl-zoo3 2.9.2 hyperparams/ars.yml (sb3-contrib), td3.yml, sac.yml, ppo.yml, entries Hopper-v4"
        " (the v5 dynamics are v4's)",
    hyperparams={
        "ars": {"policy": "LinearPolicy", "n_envs": 1, "n_timesteps": 7_000_000, "learning_rate": 0.01,
                "delta_std": 0.025, "n_delta": 8, "n_top": 4, "alive_bonus_offset": -1, "normalize": True},
        "td3": {"n_timesteps": 1_000_000, "learning_starts": 10_000, "noise_type": "normal", "noise_std": 0.1,
                "train_freq": 1, "gradient_steps": 1, "learning_rate": 1e-3, "batch_size": 256,
                "policy_kwargs": {"net_arch": [400, 300]}},
        "sac": {"n_timesteps": 1_000_000, "learning_starts": 10_000},
        "ppo": {"normalize": True, "n_envs": 1, "n_timesteps": 1_000_000, "batch_size": 32, "n_steps": 512,
                "gamma": 0.999, "learning_rate": 9.80828e-05, "ent_coef": 0.00229519, "clip_range": 0.2, "n_epochs": 5,
                "gae_lambda": 0.99, "max_grad_norm": 0.7, "vf_coef": 0.835671,
                "policy_kwargs": {"log_std_init": -2, "ortho_init": False, "activation_fn": "relu",
                                  "net_arch": {"pi": [256, 256], "vf": [256, 256]}}},
    },
)
