"""Gymnasium Acrobot-v1: swing a two-link arm's tip above a line by torquing the middle joint."""

import numpy as np

from treegen.plants.base import Feature, PerturbationAxis, Plant, Signal, discrete_action
from treegen.plants.anchors import ITER_CLASSIC
from treegen.plants.dynamics import Dynamics

# gymnasium/envs/classic_control/acrobot.py ("book" dynamics, no torque noise)
DT = 0.2
LINK_LENGTH_1, LINK_MASS_1, LINK_MASS_2 = 1.0, 1.0, 1.0
LINK_COM_POS_1, LINK_COM_POS_2, LINK_MOI = 0.5, 0.5, 1.0
MAX_VEL_1, MAX_VEL_2 = 4 * np.pi, 9 * np.pi
AVAIL_TORQUE = (-1.0, 0.0, +1)
PI = np.pi


def _dsdt(s, a, ops):
    m1, m2, l1, lc1, lc2, I1, I2, g = (LINK_MASS_1, LINK_MASS_2, LINK_LENGTH_1, LINK_COM_POS_1, LINK_COM_POS_2,
                                       LINK_MOI, LINK_MOI, 9.8)
    theta1, theta2, dtheta1, dtheta2 = s
    d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * ops.cos(theta2)) + I1 + I2
    d2 = m2 * (lc2**2 + l1 * lc2 * ops.cos(theta2)) + I2
    phi2 = m2 * lc2 * g * ops.cos(theta1 + theta2 - PI / 2.0)
    phi1 = (-m2 * l1 * lc2 * ops.sq(dtheta2) * ops.sin(theta2)
            - 2 * m2 * l1 * lc2 * dtheta2 * dtheta1 * ops.sin(theta2)
            + (m1 * lc1 + m2 * l1) * g * ops.cos(theta1 - PI / 2) + phi2)
    ddtheta2 = (a + d2 / d1 * phi1 - m2 * l1 * lc2 * ops.sq(dtheta1) * ops.sin(theta2) - phi2) / (
        m2 * lc2**2 + I2 - ops.sq(d2) / d1)
    ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
    return dtheta1, dtheta2, ddtheta1, ddtheta2


def step(state, action, ops):
    """AcrobotEnv.step: one classic RK4 step of dt (the torque held), then wrap both angles and bound both speeds."""
    a = ops.choose(action, AVAIL_TORQUE)
    dt = DT - 0  # rk4's t[1] - t[0]
    dt2 = dt / 2.0
    y0 = tuple(state)
    k1 = _dsdt(y0, a, ops)
    k2 = _dsdt(tuple(y + dt2 * k for y, k in zip(y0, k1)), a, ops)
    k3 = _dsdt(tuple(y + dt2 * k for y, k in zip(y0, k2)), a, ops)
    k4 = _dsdt(tuple(y + dt * k for y, k in zip(y0, k3)), a, ops)
    ns = [y + dt / 6.0 * (q1 + 2 * q2 + 2 * q3 + q4) for y, q1, q2, q3, q4 in zip(y0, k1, k2, k3, k4)]
    return (ops.wrap(ns[0], -PI, PI), ops.wrap(ns[1], -PI, PI), ops.clip(ns[2], -MAX_VEL_1, MAX_VEL_1),
            ops.clip(ns[3], -MAX_VEL_2, MAX_VEL_2))


def observe(state, ops):
    t1, t2, d1, d2 = state
    return (ops.f32(ops.cos(t1)), ops.f32(ops.sin(t1)), ops.f32(ops.cos(t2)), ops.f32(ops.sin(t2)), ops.f32(d1),
            ops.f32(d2))


DYNAMICS = Dynamics(
    state_names=("theta1", "theta2", "theta1_dot", "theta2_dot"), step=step, observe=observe,
    state_low=(-PI, -PI, -MAX_VEL_1, -MAX_VEL_2), state_high=(PI, PI, MAX_VEL_1, MAX_VEL_2),
    reset_low=(-0.1,) * 4, reset_high=(0.1,) * 4, integrator="classic RK4, one step of dt 0.2",
    source="gymnasium/envs/classic_control/acrobot.py", periodic=(2 * PI, 2 * PI, 0.0, 0.0),
    obs_state=(-1, -1, -1, -1, 2, 3))


def _terminated(obs: np.ndarray) -> np.ndarray:
    c1, s1, c2, s2 = obs[:, 0], obs[:, 1], obs[:, 2], obs[:, 3]
    return -c1 - (c1 * c2 - s1 * s2) > 1.0  # -cos(t1) - cos(t1 + t2) > 1


PLANT = Plant(
    id="Acrobot-v1",
    env_id="Acrobot-v1",
    engine="gymnasium",
    observation=(
        Signal("cos_theta1", "", -1.0, 1.0, "cosine of the first link's angle from hanging down"),
        Signal("sin_theta1", "", -1.0, 1.0),
        Signal("cos_theta2", "", -1.0, 1.0, "cosine of the second link's angle, relative to the first"),
        Signal("sin_theta2", "", -1.0, 1.0),
        Signal("theta1_dot", "rad/s", -4 * np.pi, 4 * np.pi, "clipped to +-4 pi"),
        Signal("theta2_dot", "rad/s", -9 * np.pi, 9 * np.pi, "clipped to +-9 pi"),
    ),
    action=discrete_action("torque", "minus", "zero", "plus"),  # -1, 0, +1 N m on the joint
    control_period=0.2,
    episode_steps=500,
    reward_threshold=-100.0,
    # theta1, theta2, both velocities uniform in +-0.1: in observation coordinates
    reset_low=(np.cos(0.1), -np.sin(0.1), np.cos(0.1), -np.sin(0.1), -0.1, -0.1),
    reset_high=(1.0, np.sin(0.1), 1.0, np.sin(0.1), 0.1, 0.1),
    failure="terminates (a success) when -cos(theta1) - cos(theta1 + theta2) > 1",
    terminated=_terminated,
    perturbations=(PerturbationAxis("sensor_noise", "sensor_noise", "", (0.01, 0.02, 0.05, 0.1)),),
    features=(
        Feature("tip_height", (("cos_theta1", -1.0),), products=(("cos_theta1", "cos_theta2", -1.0),
                                                               ("sin_theta1", "sin_theta2", 1.0)),
                why="-cos(t1) - cos(t1 + t2): the goal line is at 1"),
    ),
    dynamics=DYNAMICS,
    # target 8 leaves: depth 3 class leaves over the plant's features (tip_height, a quadratic form, among them), 5%
    # random actions (10% gave -86.8, 5% with 10 DAgger rounds -84.0 on seeds 30,000,000..), episodes end at the goal
    recipe=(("features", "plant"), ("max_depth", 3), ("leaves", "constant"), ("sigma", 0.05),
            ("rollout_episodes", 40), ("rollout_steps", 500), ("dagger_iters", 10), ("validation_episodes", 50)),
    reset_noise=0.1,
    reset_width_options=("low", "high"),
    success="goal",
    anchors=(ITER_CLASSIC,),
    zoo="rl-zoo3 2.9.2 hyperparams/ars.yml (sb3-contrib), dqn.yml, ppo.yml, entries Acrobot-v1",
    hyperparams={
        "ars": {"n_timesteps": 500_000, "policy": "MlpPolicy", "n_envs": 1, "normalize": True, "learning_rate": 0.018,
                "n_delta": 4, "n_top": 1, "delta_std": 0.1, "policy_kwargs": {"net_arch": [16]}, "zero_policy": False},
        "dqn": {"n_timesteps": 100_000, "learning_rate": 6.3e-4, "batch_size": 128, "buffer_size": 50_000,
                "learning_starts": 0, "gamma": 0.99, "target_update_interval": 250, "train_freq": 4,
                "gradient_steps": -1, "exploration_fraction": 0.12, "exploration_final_eps": 0.1,
                "policy_kwargs": {"net_arch": [256, 256]}},
        "ppo": {"normalize": True, "n_envs": 16, "n_timesteps": 1_000_000, "n_steps": 256, "gae_lambda": 0.94,
                "gamma": 0.99, "n_epochs": 4, "ent_coef": 0.0},
    },
)
