"""The MuJoCo one-period step matches gymnasium's, and the linearisation predicts small steps."""

import numpy as np

from treegen import plant
from treegen.linear_model import LinearPlant, MujocoPlant, linearize


def test_step_matches_gymnasium():
    env = plant.make_env()
    mj = MujocoPlant()
    for seed, force in [(0, 0.0), (3, 1.3), (7, -2.9), (11, 5.0)]:
        env.reset(seed=seed)
        s = env._get_obs().copy()
        obs, *_ = env.step(np.array([np.clip(force, plant.ACTION_LOW, plant.ACTION_HIGH)]))
        assert np.array_equal(obs, mj.step(s, force))


def test_linearisation_predicts_small_steps_and_round_trips():
    lp = linearize()
    mj = MujocoPlant()
    rng = np.random.default_rng(0)
    for _ in range(20):
        s = rng.uniform(-1e-3, 1e-3, 4)
        u = float(rng.uniform(-0.1, 0.1))
        assert np.max(np.abs(lp.step(s, u) - mj.step(s, u))) < 1e-5
    # the upright pole is unstable and a positive force pushes the cart to +x
    assert np.max(np.abs(np.linalg.eigvals(lp.A))) > 1.0 and lp.B[2] > 0
    again = LinearPlant.from_dict(lp.to_dict())
    assert np.array_equal(again.A, lp.A) and np.array_equal(again.c, lp.c)
