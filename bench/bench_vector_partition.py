"""A shared partition (one multi-output tree, a law per output per leaf) against one tree per output, on Hopper-v5's
width (11 inputs, 3 torques in [-1, 1]) with a seeded synthetic teacher: fidelity (R^2 per output on held-out
states) at equal depth, and the leaves each needs.

    python bench/bench_vector_partition.py [--depth 3] [--samples 20000] [--seed 0]

By default the teacher is synthetic: u = tanh(W x + 0.5 sin(V x)) with seeded W, V, so the three torques share
some structure and differ in the rest. `--shipped` labels the states the shipped Hopper teacher visits instead
(its own episodes, half for fitting and half held out), which is the comparison on a trained policy.

    python bench/bench_vector_partition.py --shipped [--depth 5] [--episodes 20]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from treegen import plants  # noqa: E402
from treegen.distill import DistillConfig, fit_for_actions  # noqa: E402
from treegen.tree import Feature  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--depth", type=int, default=3)
    p.add_argument("--samples", type=int, default=20000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--shipped", action="store_true", help="label the shipped Hopper teacher's own visited states")
    p.add_argument("--episodes", type=int, default=20, help="with --shipped: teacher episodes (half held out)")
    a = p.parse_args(argv)
    plant = plants.get("Hopper-v5")
    actions = plants.tree_actions(plant.action)
    rng = np.random.default_rng(a.seed)
    if a.shipped:
        from treegen.resources import shipped_teacher
        from treegen.rollouts import rollout
        from treegen.teacher import load_teacher

        teacher = load_teacher(shipped_teacher(plant.id), plant)
        half = a.episodes // 2
        fit_x = rollout(teacher.act, half, plant.episode_steps, seed=8_000_000 + a.seed, plant=plant).visited_states()
        held = rollout(teacher.act, half, plant.episode_steps, seed=9_000_000 + a.seed, plant=plant).visited_states()
        x = np.concatenate([fit_x, held])
        y = teacher.act(x)
        a.samples = len(fit_x)
        train, test = slice(0, len(fit_x)), slice(len(fit_x), None)
    else:
        lo, hi = np.array([s.low for s in plant.observation]), np.array([s.high for s in plant.observation])
        x = rng.uniform(lo, hi, size=(2 * a.samples, plant.obs_dim))
        w, v = rng.normal(size=(2, plant.obs_dim, len(actions))) / np.sqrt(plant.obs_dim)
        y = np.tanh(x @ w + 0.5 * np.sin(x @ v * 3.0))
        train, test = slice(0, a.samples), slice(a.samples, None)
    feats = tuple(Feature(n, ((i, 1.0),)) for i, n in enumerate(plant.obs_names))
    cfg = DistillConfig(max_depth=a.depth, leaves="affine", seed=a.seed)
    weights = np.ones(a.samples)

    def r2(pred, truth):
        return 1.0 - ((pred - truth) ** 2).sum(axis=0) / ((truth - truth.mean(axis=0)) ** 2).sum(axis=0)

    shared = fit_for_actions(cfg, feats, x[train], y[train], weights, actions, plant.obs_names)
    rows = [("shared partition", r2(shared.predict(x[test]), y[test]), len(shared.leaves))]
    per = [fit_for_actions(cfg, feats, x[train], y[train][:, j], weights, (actions[j],), plant.obs_names)
           for j in range(len(actions))]
    rows.append(("one tree per output", r2(np.stack([t.predict(x[test]) for t in per], axis=1), y[test]),
                 sum(len(t.leaves) for t in per)))
    deeper = fit_for_actions(DistillConfig(max_depth=a.depth + 1, leaves="affine", seed=a.seed), feats, x[train],
                             y[train], weights, actions, plant.obs_names)
    rows.append((f"shared, depth {a.depth + 1}", r2(deeper.predict(x[test]), y[test]), len(deeper.leaves)))
    print(f"depth {a.depth}, {a.samples} training states, R^2 on {len(x) - a.samples} held-out states"
          + (" (the shipped teacher's own episodes)" if a.shipped else " (synthetic teacher)"))
    print(f"{'layout':24} {'leaves':>6}  " + "  ".join(f"{n:>13}" for n in (o.name for o in actions)) + "   mean")
    for name, score, leaves in rows:
        print(f"{name:24} {leaves:6d}  " + "  ".join(f"{s:13.4f}" for s in score) + f"  {score.mean():.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
