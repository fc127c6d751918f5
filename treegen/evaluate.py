"""Closed-loop and fidelity metrics for any policy: the same code measures the teacher and the tree."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from treegen import plant
from treegen.errors import TreegenError
from treegen.rollouts import Trajectories, noisy_oracle, rollout

DEADBAND = 0.15  # N: forces below this are "off", so their sign flips are not chatter
STEADY_AFTER_S = 2.0
HELDOUT_SEED = 900_000
EVAL_SEED = 1000


def sign_switches(actions: np.ndarray, deadband: float = 0.0) -> int:
    """Sign changes along one action sequence; actions with |u| <= deadband (and exact zeros) carry no sign."""
    u = np.asarray(actions, dtype=np.float64)
    u = u[~np.isnan(u)]
    s = np.sign(u) * (np.abs(u) > deadband)
    s = s[s != 0]
    return int(np.count_nonzero(s[1:] != s[:-1]))


def sign_switches_per_s(actions: np.ndarray, dt: float = plant.CONTROL_PERIOD, deadband: float = 0.0) -> float:
    """Sign switches per second of simulated time for one episode."""
    n = int(np.count_nonzero(~np.isnan(np.asarray(actions, dtype=np.float64))))
    return sign_switches(actions, deadband) / (n * dt) if n else 0.0


def fidelity(pred: np.ndarray, target: np.ndarray) -> dict:
    """Action MSE and R^2 of pred against the teacher's target."""
    pred, target = np.asarray(pred, np.float64), np.asarray(target, np.float64)
    mse = float(np.mean((pred - target) ** 2))
    ss_tot = float(np.sum((target - target.mean()) ** 2))
    r2 = 1.0 - float(np.sum((pred - target) ** 2)) / ss_tot if ss_tot > 0 else float("nan")
    return {"mse": mse, "r2": r2}


def closed_loop_metrics(traj: Trajectories, steps: int) -> dict:
    """Success, return, excursions and chattering of a set of episodes."""
    theta, x = traj.obs[..., 1], traj.obs[..., 0]
    steady = int(round(STEADY_AFTER_S / plant.CONTROL_PERIOD))
    success = traj.lengths >= steps
    per_ep_raw = [sign_switches_per_s(a) for a in traj.act]
    per_ep_db = [sign_switches_per_s(a, deadband=DEADBAND) for a in traj.act]
    return {
        "episodes": int(len(traj.lengths)),
        "steps": int(steps),
        "success_rate": float(np.mean(success)),
        "mean_return": float(np.mean(traj.rewards)),
        "mean_length": float(np.mean(traj.lengths)),
        "max_abs_theta": float(np.nanmax(np.abs(theta))),
        "max_abs_theta_steady": float(np.nanmax(np.abs(theta[:, steady:]))) if theta.shape[1] > steady and
        not np.all(np.isnan(theta[:, steady:])) else None,
        "max_abs_x": float(np.nanmax(np.abs(x))),
        "sign_switches_per_s": float(np.mean(per_ep_raw)),
        "sign_switches_per_s_deadband": float(np.mean(per_ep_db)),
        "deadband": DEADBAND,
    }


def heldout_states(teacher, n_episodes: int = 20, steps: int = 300, sigma: float = 0.5, seed: int = HELDOUT_SEED):
    """States the distillation never saw: noisy teacher rollouts on their own seeds, with clean labels."""
    states, labels, _ = noisy_oracle(teacher.act, n_episodes, steps, sigma, seed)
    return states, labels


def evaluate_policy(act, teacher, episodes: int = 50, steps: int = plant.EPISODE_STEPS, seed: int = EVAL_SEED,
                    heldout=None, init_noise: float = plant.RESET_NOISE) -> tuple[dict, Trajectories]:
    """Closed-loop metrics of a batch policy plus its fidelity to the teacher (held-out and on its own states)."""
    traj = rollout(act, episodes, steps, seed, init_noise)
    m = closed_loop_metrics(traj, steps)
    if teacher is not None and getattr(act, "__self__", None) is not teacher:
        hs, hl = heldout if heldout is not None else heldout_states(teacher)
        m.update(fidelity(act(hs), hl))
        own = traj.visited_states()
        m.update({f"{k}_visited": v for k, v in fidelity(act(own), teacher.act(own)).items()})
    return m, traj


def tree_summary(tree) -> dict:
    return {"depth": tree.depth, "leaves": len(tree.leaves),
            "action_levels": len({nd.value for nd in tree.leaves}), "nodes": len(tree.nodes)}


def evaluate_tree_file(tree_path, teacher_dir=None, episodes: int = 50, seed: int = EVAL_SEED, report=None) -> dict:
    """Tree and teacher side by side on the same seeds; optionally written as JSON."""
    from treegen import tree as tree_mod
    from treegen.teacher import SHIPPED_TEACHER, load_teacher

    t = tree_mod.load(tree_path)
    if tuple(t.inputs) != plant.OBS_NAMES:
        raise TreegenError(f"{tree_path}: field 'inputs': {list(t.inputs)} are not the pendulum's observation "
                           f"{list(plant.OBS_NAMES)}, so it cannot be run in closed loop")
    teacher = load_teacher(teacher_dir or SHIPPED_TEACHER)
    heldout = heldout_states(teacher)
    tree_m, _ = evaluate_policy(t.predict, teacher, episodes, seed=seed, heldout=heldout)
    tree_m.update(tree_summary(t))
    teacher_m, _ = evaluate_policy(teacher.act, teacher, episodes, seed=seed)
    result = {"tree": tree_m, "teacher": teacher_m, "tree_file": str(tree_path), "tree_sha256": t.sha256}
    if report:
        from treegen.tree import atomic_write, canonical_json

        atomic_write(Path(report), canonical_json(result))
    return result


COLUMNS = ("success_rate", "mean_return", "max_abs_theta", "max_abs_theta_steady", "max_abs_x", "sign_switches_per_s",
           "sign_switches_per_s_deadband", "mse", "r2", "r2_visited", "depth", "leaves")


def format_table(result: dict, rows=("teacher", "tree")) -> str:
    """A plain-text table with one row per policy."""
    head = ["policy"] + list(COLUMNS)
    lines = [head]
    for r in rows:
        m = result[r]
        lines.append([r] + [format_cell(m.get(c)) for c in COLUMNS])
    widths = [max(len(row[i]) for row in lines) for i in range(len(head))]
    return "\n".join("  ".join(cell.rjust(w) for cell, w in zip(row, widths)) for row in lines)


def format_cell(v) -> str:
    """A metric as a table cell: 4 significant digits, '-' for none."""
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def collect_traces(tree, teacher, episodes: int = 5, steps: int = plant.EPISODE_STEPS, seed: int = EVAL_SEED,
                   heldout=None) -> dict:
    """Arrays the report plots from: fidelity states, closed-loop episodes of both policies, the learning curve."""
    hs, hl = heldout if heldout is not None else heldout_states(teacher)
    t_traj = rollout(teacher.act, episodes, steps, seed)
    s_traj = rollout(tree.predict, episodes, steps, seed)
    curve = teacher.meta.get("learning_curve", [])
    return {
        "fidelity_states": hs, "fidelity_teacher": hl, "fidelity_tree": tree.predict(hs),
        "teacher_obs": t_traj.obs, "teacher_act": t_traj.act, "tree_obs": s_traj.obs, "tree_act": s_traj.act,
        "curve_step": np.array([float(c["step"]) for c in curve]),
        "curve_return": np.array([float(c["eval_mean_return"]) for c in curve]),
        "dt": np.array(plant.CONTROL_PERIOD),
    }


def write_json(path: Path, obj) -> None:
    from treegen.tree import atomic_write

    atomic_write(path, (json.dumps(obj, indent=1, sort_keys=True) + "\n").encode())
