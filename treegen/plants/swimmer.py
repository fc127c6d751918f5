"""MuJoCo Swimmer-v5: a three-link swimmer in viscous fluid, two joint torques, rewarded for forward speed."""

import numpy as np

from treegen.plants.base import MujocoSteps, PerturbationAxis, Plant, Signal, box_action
from treegen.plants.dynamics import NONE, Certify


def _observe(s: dict) -> np.ndarray:
    return np.concatenate([s["qpos"][:, 2:], s["qvel"]], axis=1)


def _reward(s: dict, action: np.ndarray, terminated: np.ndarray, env) -> np.ndarray:
    x_velocity = (s["qpos"][:, 0] - s["qpos_before"][:, 0]) / env.dt
    forward_reward = env._forward_reward_weight * x_velocity
    ctrl_cost = env._ctrl_cost_weight * np.sum(np.square(action), axis=1)
    return forward_reward - ctrl_cost

PLANT = Plant(
    id="Swimmer-v5",
    env_id="Swimmer-v5",
    engine="mujoco",
    observation=(
        Signal("tip_angle", "rad", -3.14, 3.14, "angle of the front tip"),
        Signal("joint1_angle", "rad", -1.75, 1.75),
        Signal("joint2_angle", "rad", -1.75, 1.75),
        Signal("tip_vx", "m/s", -1.0, 1.0),
        Signal("tip_vy", "m/s", -1.0, 1.0),
        Signal("tip_angular_velocity", "rad/s", -3.0, 3.0),
        Signal("joint1_velocity", "rad/s", -5.0, 5.0),
        Signal("joint2_velocity", "rad/s", -5.0, 5.0),
    ),
    action=box_action(("torque_joint1", "", -1.0, 1.0), ("torque_joint2", "", -1.0, 1.0)),  # gear 150
    control_period=0.04,
    episode_steps=1000,
    reward_threshold=360.0,
    reset_low=(-0.1,) * 3 + (-0.1,) * 5,
    reset_high=(0.1,) * 3 + (0.1,) * 5,
    failure="never terminates; truncated after 1000 steps",
    terminated=None,
    perturbations=(
        PerturbationAxis("sensor_noise", "sensor_noise", "", (0.01, 0.02, 0.05, 0.1)),
        PerturbationAxis("gear", "model", "x", (0.8, 0.6, 0.4), target="0", field="actuator_gear"),  # its actuators are unnamed: by index
    ),
    mujoco=MujocoSteps(_observe, _reward),
    certify=Certify(NONE, reason="it has no rest state to hold (its task is to swim), so there is no set to certify "
                                 "invariant"),
    reset_noise=0.1,
    plot_signals=("tip_angle", "joint1_angle", "joint2_angle", "tip_vx"),
    # target 16 leaves; 4 suffice: the ARS teacher is a clipped linear law, and a ridge law per joint torque per leaf
    # holds it (on the validation seeds: depth 1, 284.0; depth 2, 295.9; depth 4, 296.0; teacher 297.3). The swimmer
    # never fails, so every DAgger round runs and the best validation return is kept
    recipe=(("features", "raw"), ("max_depth", 2), ("leaves", "affine"), ("sigma", 0.1), ("rollout_episodes", 10),
            ("rollout_steps", 1000), ("dagger_iters", 3), ("validation_episodes", 5)),
    zoo="rl-zoo3 2.9.2 hyperparams/ars.yml (sb3-contrib), td3.yml, sac.yml, ppo.yml, entries Swimmer-v4"
        " (the v5 dynamics are v4's)",
    hyperparams={
        "ars": {"policy": "LinearPolicy", "n_envs": 1, "n_timesteps": 2_000_000, "learning_rate": 0.02,
                "delta_std": 0.01, "n_delta": 1, "n_top": 1, "alive_bonus_offset": 0},
        "td3": {"n_timesteps": 1_000_000, "learning_starts": 10_000, "noise_type": "normal", "noise_std": 0.1,
                "train_freq": 1, "gradient_steps": 1, "learning_rate": 1e-3, "batch_size": 256, "gamma": 0.9999,
                "policy_kwargs": {"net_arch": [400, 300]}},
        "sac": {"n_timesteps": 1_000_000, "learning_starts": 10_000, "gamma": 0.999},
        "ppo": {"normalize": True, "n_timesteps": 1_000_000, "gamma": 0.9999, "n_envs": 4, "n_steps": 1024,
                "batch_size": 256, "learning_rate": 6e-4, "gae_lambda": 0.98},
    },
)
