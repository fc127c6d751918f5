"""Gymnasium MountainCarContinuous-v0: an underpowered car rocks out of a valley to the flag at x >= 0.45."""

import numpy as np

from treegen.plants.base import Feature, PerturbationAxis, Plant, Signal, box_action
from treegen.plants.anchors import ITER_CLASSIC
from treegen.plants.dynamics import Dynamics

# gymnasium/envs/classic_control/continuous_mountain_car.py
GOAL_POSITION = 0.45
MIN_POSITION, MAX_POSITION, MAX_SPEED, MIN_ACTION, MAX_ACTION = -1.2, 0.6, 0.07, -1.0, 1.0
POWER32 = float(np.float32(0.0015))  # force * power multiplies a float32 force by 0.0015 cast to float32


def step(state, action, ops):
    """Continuous_MountainCarEnv.step: velocity first, then position, each clipped; the state is stored float32."""
    position, velocity = state
    a = ops.f32(action)
    # min(max(a, -1.0), 1.0) keeps the float32 a inside the bounds (a float32 product), else a Python float
    inside = ops.both(ops.not_(ops.lt(a, MIN_ACTION)), ops.not_(ops.gt(a, MAX_ACTION)))
    force = ops.clip(a, MIN_ACTION, MAX_ACTION)
    cosine = ops.cos(ops.state32(3 * position))  # 3 * a float32 position is a float32 product
    # a float32 force makes `force * power - 0.0025 * math.cos(...)` float32 arithmetic (the Python floats cast
    # to float32 first); a clipped force is a Python float, and all of it float64
    inc = ops.select(inside, ops.f32(ops.f32(force * POWER32) - ops.f32(0.0025 * cosine)),
                     force * 0.0015 - 0.0025 * cosine)
    # += in the state's dtype: a float32 velocity casts a Python-float inc to float32 first
    velocity = ops.clip(ops.state32(velocity + ops.state32(inc)), -MAX_SPEED, MAX_SPEED)
    position = ops.clip(ops.state32(position + velocity), MIN_POSITION, MAX_POSITION)
    velocity = ops.select(ops.both(ops.eq(position, MIN_POSITION), ops.lt(velocity, 0)), 0.0, velocity)
    return ops.f32(position), ops.f32(velocity)


def observe(state, ops):
    return ops.f32(state[0]), ops.f32(state[1])


DYNAMICS = Dynamics(
    state_names=("position", "velocity"), step=step, observe=observe,
    state_low=(MIN_POSITION, -MAX_SPEED), state_high=(MAX_POSITION, MAX_SPEED),
    reset_low=(-0.6, 0.0), reset_high=(-0.4, 0.0),
    integrator="explicit Euler (semi-implicit: position uses the new velocity), one unit step",
    source="gymnasium/envs/classic_control/continuous_mountain_car.py", periodic=(0.0, 0.0), obs_state=(0, 1))


def _terminated(obs: np.ndarray) -> np.ndarray:
    return (obs[:, 0] >= GOAL_POSITION) & (obs[:, 1] >= 0.0)


def _observe(env) -> np.ndarray:
    return np.array(env.state, dtype=np.float32)


PLANT = Plant(
    id="MountainCarContinuous-v0",
    env_id="MountainCarContinuous-v0",
    engine="gymnasium",
    observation=(
        Signal("position", "m", -1.2, 0.6, "car position (clipped to [-1.2, 0.6])"),
        Signal("velocity", "m/s", -0.07, 0.07, "car velocity (clipped to +-0.07)"),
    ),
    action=box_action(("force", "", -1.0, 1.0)),
    control_period=1.0,  # one step is the unit of time
    episode_steps=999,
    reward_threshold=90.0,
    reset_low=(-0.6, 0.0),
    reset_high=(-0.4, 0.0),
    failure="terminates (a success) at position >= 0.45 with velocity >= 0; truncated after 999 steps",
    terminated=_terminated,
    perturbations=(
        PerturbationAxis("push", "kick", "m/s", (0.005, 0.01, 0.02), target="velocity"),
        PerturbationAxis("sensor_noise", "sensor_noise", "", (0.001, 0.005, 0.01, 0.02)),
    ),
    features=(
        Feature("velocity_sign", (("velocity", 1.0),),
                why="push along the velocity: the energy pump that rocks the car out of the valley"),
    ),
    dynamics=DYNAMICS,
    specs=(("verify", "mountain_car.toml"), ("certify", "certify-mountaincar.toml")),
    # the shipped teacher is the gentle pump (examples/oracle_teachers/mountain_car_gentle_pump.py): the velocity's
    # sign, then the position, four constant leaves, so a depth-2 constant tree holds it exactly; two DAgger rounds
    # over whole episodes. On the plants grid's seeds the tree returns 98.7, its teacher 98.7 (the full-force pump
    # it replaced: 89.4)
    recipe=(("features", "plant"), ("max_depth", 2), ("leaves", "constant"), ("rollout_steps", 999),
            ("dagger_iters", 2), ("validation_episodes", 20)),
    kick_state=(("velocity", 1),),  # env.state = [position, velocity]
    gym_observe=_observe,
    success="goal",
    # rl-zoo3 hyperparams/td3.yml MountainCarContinuous-v0 explores with noise std 0.5 (Ornstein-Uhlenbeck there)
    extra=(("td3", (("total_timesteps", 50_000), ("learning_starts", 10_000), ("exploration_noise", 0.5),
                    ("eval_every", 5000))),),
    anchors=(ITER_CLASSIC,),
    zoo="rl-zoo3 2.9.2 hyperparams/ars.yml (sb3-contrib), sac.yml, td3.yml, ppo.yml, entries MountainCarContinuous-v0",
    hyperparams={
        "ars": {"n_timesteps": 500_000, "policy": "MlpPolicy", "n_envs": 1, "normalize": True, "learning_rate": 0.018,
                "n_delta": 4, "n_top": 1, "delta_std": 0.2, "policy_kwargs": {"net_arch": [16]}, "zero_policy": False},
        "sac": {"n_timesteps": 50_000, "learning_rate": 3e-4, "buffer_size": 50_000, "batch_size": 512, "ent_coef": 0.1,
                "train_freq": 32, "gradient_steps": 32, "gamma": 0.9999, "tau": 0.01, "learning_starts": 0,
                "use_sde": True, "policy_kwargs": {"log_std_init": -3.67, "net_arch": [64, 64], "use_expln": True}},
        "td3": {"n_timesteps": 300_000, "noise_type": "ornstein-uhlenbeck", "noise_std": 0.5, "gradient_steps": 1,
                "train_freq": 1, "learning_rate": 1e-3, "batch_size": 256, "policy_kwargs": {"net_arch": [400, 300]}},
        "ppo": {"normalize": True, "n_envs": 1, "n_timesteps": 20_000, "batch_size": 256, "n_steps": 8,
                "gamma": 0.9999, "learning_rate": 7.77e-05, "ent_coef": 0.00429, "clip_range": 0.1, "n_epochs": 10,
                "gae_lambda": 0.9, "max_grad_norm": 5, "vf_coef": 0.19, "use_sde": True,
                "policy_kwargs": {"log_std_init": -3.29, "ortho_init": False}},
    },
)
