"""Gymnasium Pendulum-v1: swing a torque-limited pendulum up from any angle and hold it upright."""

import math

import numpy as np

from treegen.plants.base import Feature, PerturbationAxis, Plant, Signal, box_action
from treegen.plants.anchors import ITER_CLASSIC
from treegen.plants.dynamics import Dynamics

# gymnasium/envs/classic_control/pendulum.py
MAX_SPEED, MAX_TORQUE, DT, G, M, L = 8, 2.0, 0.05, 10.0, 1.0, 1.0


def step(state, action, ops):
    """PendulumEnv.step: explicit Euler on theta_dot first; theta is never wrapped (the observation is cos, sin)."""
    th, thdot = state
    u = ops.clip(ops.f32(action), -MAX_TORQUE, MAX_TORQUE)  # the float32 Box action, clipped in float32
    # 3.0 / (m * l**2) * u is float32 arithmetic (a float32 u); the sum with the float64 gravity term is float64
    newthdot = thdot + (3 * G / (2 * L) * ops.sin(th) + ops.f32(3.0 / (M * L**2) * u)) * DT
    newthdot = ops.clip(newthdot, -MAX_SPEED, MAX_SPEED)
    newth = th + newthdot * DT
    return newth, newthdot


def observe(state, ops):
    th, thdot = state
    return ops.f32(ops.cos(th)), ops.f32(ops.sin(th)), ops.f32(thdot)


DYNAMICS = Dynamics(
    state_names=("theta", "theta_dot"), step=step, observe=observe,
    state_low=(-1e6, -MAX_SPEED), state_high=(1e6, MAX_SPEED),
    reset_low=(-math.pi, -1.0), reset_high=(math.pi, 1.0),
    integrator="explicit Euler (semi-implicit: theta uses the new theta_dot), dt 0.05",
    source="gymnasium/envs/classic_control/pendulum.py", periodic=(2 * math.pi, 0.0), obs_state=(-1, -1, 1))

def _observe(env) -> np.ndarray:
    return env._get_obs()


PLANT = Plant(
    id="Pendulum-v1",
    env_id="Pendulum-v1",
    engine="gymnasium",
    observation=(
        Signal("cos_theta", "", -1.0, 1.0, "cosine of the angle from upright"),
        Signal("sin_theta", "", -1.0, 1.0, "sine of the angle from upright"),
        Signal("theta_dot", "rad/s", -8.0, 8.0, "angular velocity (clipped to +-8)"),
    ),
    action=box_action(("torque", "N m", -2.0, 2.0)),
    control_period=0.05,
    episode_steps=200,
    reward_threshold=None,  # Gymnasium sets none; -200 is the usual bar (rl-zoo3 reaches -157)
    # theta uniform in [-pi, pi], theta_dot in [-1, 1]
    reset_low=(-1.0, -1.0, -1.0),
    reset_high=(1.0, 1.0, 1.0),
    failure="never terminates; truncated after 200 steps",
    terminated=None,
    perturbations=(
        PerturbationAxis("push", "kick", "rad/s", (0.5, 1.0, 2.0, 4.0), target="theta_dot"),
        PerturbationAxis("sensor_noise", "sensor_noise", "", (0.01, 0.02, 0.05, 0.1)),
    ),
    features=(
        # m = l = 1, g = 10: E = (m l^2 / 6) theta_dot^2 + (m g l / 2)(cos_theta - 1) is 0 upright at rest
        Feature("energy_error", (("cos_theta", 5.0),), bias=-5.0, products=(("theta_dot", "theta_dot", 1.0 / 6.0),),
                why="the mechanical energy above the upright rest state: negative means pump, zero means coast in"),
    ),
    dynamics=DYNAMICS,
    specs=(("verify", "pendulum.toml"), ("certify", "certify-pendulum.toml")),
    # swing-up and catch in 4 leaves: theta_dot's sign, then energy_error (a quadratic feature, tree file version 4)
    # picks pump or catch; affine leaves on cos, sin, theta_dot; VIPER's Q-weighting from the SAC teacher's critic
    # (without it these settings return -731; docs/QUADRATIC_FEATURES.md measures them). Chosen on seeds 30,000,000..
    # and 40,000,000.. (100 episodes each), never the plants grid's:
    # - no DAgger: every DAgger iterate validated worse than the first fit (-206 to -1294 against -163), so 12 rounds
    #   cost 40x the CPU for the same tree;
    # - the data seed alone moves the return from -156 to -448, so 8 data draws (restarts), the best kept on 100
    #   validation episodes: -157.6 and -155.4 (the 12-round recipe: -157.5 and -165.3);
    # - exploration sigma 0.2 N m (0.5: -161.4 mean; 1.0: -704); 8 leaves (depth 3) did not help (-160.4)
    recipe=(("features", "plant"), ("max_depth", 2), ("leaves", "affine"), ("viper", True), ("rollout_steps", 200),
            ("dagger_iters", 0), ("sigma", 0.2), ("restarts", 8), ("validation_episodes", 100)),
    reset_noise=float(np.pi),  # the reset's theta half-width (Gymnasium's x_init)
    reset_width_options=("x_init",),
    kick_state=(("theta_dot", 1),),  # env.state = [theta, theta_dot]
    gym_observe=_observe,
    success="return",
    success_threshold=-200.0,
    # rl-zoo3 hyperparams/td3.yml Pendulum-v1: gamma 0.98, lr 1e-3, 1e4 warm-up steps, 2e4 steps
    extra=(("td3", (("total_timesteps", 30_000), ("learning_starts", 10_000), ("learning_rate", 1e-3),
                    ("gamma", 0.98), ("eval_every", 2000))),),
    anchors=(ITER_CLASSIC,),
    zoo="rl-zoo3 2.9.2 hyperparams/ars.yml (sb3-contrib), sac.yml, td3.yml, ppo.yml, entries Pendulum-v1",
    hyperparams={
        "ars": {"n_timesteps": 2_000_000, "policy": "MlpPolicy", "n_envs": 1, "normalize": True, "learning_rate": 0.018,
                "n_delta": 4, "n_top": 1, "delta_std": 0.1, "policy_kwargs": {"net_arch": [16]}, "zero_policy": False},
        "sac": {"n_timesteps": 20_000, "learning_rate": 1e-3},
        "td3": {"n_timesteps": 20_000, "gamma": 0.98, "buffer_size": 200_000, "learning_starts": 10_000,
                "noise_type": "normal", "noise_std": 0.1, "gradient_steps": 1, "train_freq": 1, "learning_rate": 1e-3,
                "policy_kwargs": {"net_arch": [400, 300]}},
        "ppo": {"n_envs": 4, "n_timesteps": 100_000, "n_steps": 1024, "gae_lambda": 0.95, "gamma": 0.9, "n_epochs": 10,
                "ent_coef": 0.0, "learning_rate": 1e-3, "clip_range": 0.2, "use_sde": True, "sde_sample_freq": 4},
    },
)
