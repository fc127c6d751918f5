"""Gymnasium LunarLanderContinuous-v3 (Box2D): land between the flags with a main and a lateral engine."""

from treegen.plants.anchors import ITER_URL
from treegen.plants.base import Anchor, PerturbationAxis, Plant, Signal, box_action
from treegen.plants.dynamics import NONE, Certify

PLANT = Plant(
    id="LunarLanderContinuous-v3",
    env_id="LunarLander-v3",
    env_kwargs=(("continuous", True),),
    engine="gymnasium",
    observation=(
        Signal("x", "", -1.5, 1.5, "horizontal position, pad at 0 (scaled)"),
        Signal("y", "", -0.5, 1.5, "height above the pad (scaled)"),
        Signal("vx", "", -2.0, 2.0, "scaled velocities"),
        Signal("vy", "", -2.0, 2.0),
        Signal("angle", "rad", -3.14, 3.14),
        Signal("angular_velocity", "", -5.0, 5.0),
        Signal("left_leg_contact", "", 0.0, 1.0),
        Signal("right_leg_contact", "", 0.0, 1.0),
    ),
    action=box_action(("main_engine", "", -1.0, 1.0), ("lateral_engine", "", -1.0, 1.0)),
    control_period=0.02,  # 50 frames per second
    episode_steps=1000,
    reward_threshold=200.0,
    reset_low=(-0.01, 1.38, -1.0, -0.6, -0.02, -0.5, 0.0, 0.0),
    reset_high=(0.01, 1.43, 1.0, 0.6, 0.02, 0.5, 0.0, 0.0),
    failure="terminates on a crash (body contact), flying off screen (|x| >= 1), or coming to rest",
    terminated=None,  # decided inside Box2D (contacts, sleep): only the environment can say
    perturbations=(PerturbationAxis("sensor_noise", "sensor_noise", "", (0.01, 0.02, 0.05)),),
    plot_signals=("x", "y", "vx", "vy", "angle"),
    # target 8 leaves: depth 3 with a ridge law per engine per leaf (SPLIT-PO lands with 1-3 linear leaves); Box2D
    # steps slowly, so few whole-episode rollouts
    recipe=(("features", "raw"), ("max_depth", 3), ("leaves", "affine"), ("sigma", 0.2), ("rollout_episodes", 10),
            ("rollout_steps", 1000), ("dagger_iters", 3), ("validation_episodes", 10)),
    packages=("box2d", "pygame"),
    certify=Certify(NONE, reason="its Box2D physics switches with the legs' and body's contacts, and treegen has no "
                                 "equations for it"),
    anchors=(Anchor("SPLIT-PO", "285 mean reward with 1-3 linear leaves (its neural network: 287)",
                    "Hellouin de Menibus, SPLIT-PO, TU Delft bachelor thesis 2025, "
                    "https://repository.tudelft.nl/record/uuid:11c406d5-8a19-47f5-bf33-73229824fc88"),
             Anchor("ITER", "solved with an oblique tree of depth 2",
                    "Engelhardt et al., Iterative Oblique Decision Trees Deliver Explainable RL Models, Algorithms "
                    f"16(6):282, 2023, {ITER_URL}")),
    zoo="rl-zoo3 2.9.2 hyperparams/ars.yml (sb3-contrib), ppo.yml, sac.yml, td3.yml, entries LunarLanderContinuous-v3",
    hyperparams={
        "ars": {"n_timesteps": 2_000_000, "policy": "MlpPolicy", "n_envs": 1, "normalize": True, "learning_rate": 0.018,
                "n_delta": 4, "n_top": 1, "delta_std": 0.1, "policy_kwargs": {"net_arch": [16]}, "zero_policy": False},
        "ppo": {"n_envs": 16, "n_timesteps": 1_000_000, "n_steps": 1024, "batch_size": 64, "gae_lambda": 0.98,
                "gamma": 0.999, "n_epochs": 4, "ent_coef": 0.01},
        "sac": {"n_timesteps": 500_000, "batch_size": 256, "learning_rate": "lin_7.3e-4", "buffer_size": 1_000_000,
                "ent_coef": "auto", "gamma": 0.99, "tau": 0.01, "train_freq": 1, "gradient_steps": 1,
                "learning_starts": 10_000, "policy_kwargs": {"net_arch": [400, 300]}},
        "td3": {"n_timesteps": 300_000, "gamma": 0.98, "buffer_size": 200_000, "learning_starts": 10_000,
                "noise_type": "normal", "noise_std": 0.1, "gradient_steps": 1, "train_freq": 1, "learning_rate": 1e-3,
                "policy_kwargs": {"net_arch": [400, 300]}},
    },
)
