"""The plant's facts in one place: MuJoCo InvertedPendulum-v5, its observation, action and failure rule."""

from __future__ import annotations

import numpy as np

ENV_ID = "InvertedPendulum-v5"
OBS_NAMES = ("x", "theta", "x_dot", "theta_dot")
OBS_UNITS = ("m", "rad", "m/s", "rad/s")
ACTION_NAME = "force"
ACTION_UNIT = "N"
ACTION_LOW = -3.0
ACTION_HIGH = 3.0
CONTROL_PERIOD = 0.04  # s: frame_skip 2 x timestep 0.02
THETA_LIMIT = 0.2  # rad: the episode fails beyond it
EPISODE_STEPS = 1000
RESET_NOISE = 0.01


def make_env():
    """One unwrapped gymnasium InvertedPendulum-v5 (no wrappers: they cost more than the physics)."""
    import gymnasium as gym

    return gym.make(ENV_ID).unwrapped


def failed(obs: np.ndarray) -> np.ndarray:
    """Gymnasium's termination rule, vectorised over rows of observations."""
    obs = np.atleast_2d(obs)
    return ~np.isfinite(obs).all(axis=1) | (np.abs(obs[:, 1]) > THETA_LIMIT)


class PlantBatch:
    """Several independent pendulums stepped in lockstep, so a policy can act on all of them at once."""

    def __init__(self, n: int, init_noise: float = RESET_NOISE):
        self.envs = [make_env() for _ in range(n)]
        self.init_noise = float(init_noise)
        self.alive = np.ones(n, dtype=bool)
        self.obs = np.zeros((n, len(OBS_NAMES)))

    def reset(self, seeds, init_noise=None) -> np.ndarray:
        """Reset episode i with seed seeds[i]; the state is drawn uniformly in +-init_noise around upright.

        init_noise, if given, is one half-width per episode (overriding the batch's).
        """
        widths = np.broadcast_to(self.init_noise if init_noise is None else np.asarray(init_noise, float), len(self.envs))
        for i, (env, seed) in enumerate(zip(self.envs, seeds)):
            env.reset(seed=int(seed))
            w = float(widths[i])
            if w != RESET_NOISE:
                rng = np.random.default_rng(int(seed))
                q = rng.uniform(-w, w, size=env.model.nq)
                v = rng.uniform(-w, w, size=env.model.nv)
                env.set_state(env.init_qpos + q, env.init_qvel + v)
            self.obs[i] = env._get_obs()
        self.alive[:] = True
        return self.obs.copy()

    def step(self, actions) -> tuple[np.ndarray, np.ndarray]:
        """Apply one force per pendulum for one control period; returns (obs, reward) and updates alive."""
        actions = np.clip(np.asarray(actions, dtype=np.float64).reshape(-1), ACTION_LOW, ACTION_HIGH)
        reward = np.zeros(len(self.envs))
        for i in np.flatnonzero(self.alive):
            obs, r, terminated, _, _ = self.envs[i].step(actions[i : i + 1])
            self.obs[i] = obs
            reward[i] = r
            if terminated:
                self.alive[i] = False
        return self.obs.copy(), reward

    def apply_push(self, i: int, qfrc: np.ndarray) -> None:
        """Add a generalised force [cart, hinge] to pendulum i for its next step (a push)."""
        self.envs[i].data.qfrc_applied[:] = qfrc

    def clear_push(self, i: int) -> None:
        self.envs[i].data.qfrc_applied[:] = 0.0

    def kick(self, i: int, dqvel) -> None:
        """Add dqvel [cart m/s, hinge rad/s] to pendulum i's velocity now (an impulsive push)."""
        self.envs[i].data.qvel[:] += np.asarray(dqvel, dtype=np.float64)
        self.obs[i] = self.envs[i]._get_obs()

    def scale_model(self, i: int, pole_mass: float = 1.0, gear: float = 1.0, cart_damping: float = 1.0) -> None:
        """Edit pendulum i's own MuJoCo model: pole mass and inertia, actuator gear, cart damping; then mj_setConst."""
        import mujoco

        env = self.envs[i]
        m = env.model
        pole = m.body("pole").id
        m.body_mass[pole] *= pole_mass  # a denser pole of the same shape: inertia scales with the mass
        m.body_inertia[pole] *= pole_mass
        m.actuator_gear[0, 0] *= gear
        m.dof_damping[m.joint("slider").dofadr[0]] *= cart_damping
        mujoco.mj_setConst(m, env.data)
