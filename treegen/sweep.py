"""Ablation sweeps: each (setting, data seed) cell is one distil-and-evaluate, run in parallel.

Backends: "joblib" (processes on this machine) or "dask" (dask.distributed: a scheduler address, or a LocalCluster
when none is given). Each cell is a pure function of its settings and seed, so every backend gives the same bytes.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from treegen.distill import DistillConfig
from treegen.errors import TreegenError
from treegen.metrics import DEADBAND

_TEACHERS: dict = {}

PERTURBED = {"perturb_push": 0.8, "perturb_reset": 0.05, "perturb_sensor_noise": 0.01, "perturb_model": 0.3}
ABLATION = [
    ("default (affine leaves, depth 2, pole_urgency Kd 0.2, sigma 0.5, DAgger up to 8)", {}),
    ("round-1 default: constant leaves, depth 7", {"leaves": "constant", "max_depth": 7}),
    ("depth 1", {"max_depth": 1}),
    ("depth 3", {"max_depth": 3}),
    ("depth 7", {"max_depth": 7}),
    ("depth 7, perturbation-aware data (kicks 0.8, resets 0.05, noise 0.01, model +-30%)",
     {"max_depth": 7, **PERTURBED}),
    ("constant leaves, depth 7, perturbation-aware data", {"leaves": "constant", "max_depth": 7, **PERTURBED}),
    ("raw features", {"features": "raw"}),
    ("teacher_projection", {"features": "teacher_projection"}),
    ("no DAgger", {"dagger_iters": 0}),
    ("sigma 0.2", {"sigma": 0.2}),
    ("sigma 1.0", {"sigma": 1.0}),
    ("VIPER Q-weighted resampling", {"viper": True}),
]


def _teacher(teacher_dir, plant_id=None):
    import torch

    from treegen.resources import shipped_teacher
    from treegen.teacher import load_teacher

    torch.set_num_threads(1)
    folder = teacher_dir or shipped_teacher(plant_id)
    key = (str(folder), plant_id)
    if key not in _TEACHERS:
        _TEACHERS[key] = load_teacher(folder, plant_id)
    return _TEACHERS[key]


def run_cell(overrides: dict, seed: int, episodes: int, teacher_dir=None, plant_id=None) -> dict:
    """Distil with one setting and data seed, then evaluate closed-loop on the standard evaluation seeds.

    plant_id: a registered plant (None: InvertedPendulum-v5); its recipe fills the settings the cell leaves out."""
    from treegen import plants
    from treegen.distill import config_for, distill
    from treegen.evaluate import EVAL_SEED, closed_loop_metrics
    from treegen.rollouts import rollout

    plant = plants.get(plant_id or plants.DEFAULT_PLANT)
    teacher = _teacher(teacher_dir, plant_id)
    steps = plant.episode_steps
    if overrides.get("policy") == "teacher":
        m = closed_loop_metrics(rollout(teacher.act, episodes, seed=EVAL_SEED, plant=plant), steps, plant=plant)
        return {**m, "leaves": None, "depth": None, "seed": seed}
    tree, _ = distill(config_for(plant, seed=seed, **overrides), teacher, plant)
    m = closed_loop_metrics(rollout(tree.predict, episodes, seed=EVAL_SEED, plant=plant), steps, plant=plant)
    return {**m, "leaves": len(tree.leaves), "depth": tree.depth, "seed": seed}


BACKENDS = ("joblib", "dask")


def parse_settings(items) -> dict:
    """FIELD=VALUE strings as DistillConfig overrides, typed from the field's default."""
    defaults = dataclasses.asdict(DistillConfig())
    out = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip().replace("-", "_")
        if not sep or name not in defaults:
            raise TreegenError(f"setting --set {item!r}: expected FIELD=VALUE with FIELD one of DistillConfig's "
                               f"({', '.join(defaults)})")
        kind = type(defaults[name])
        try:
            out[name] = {"true": True, "false": False}[text.lower()] if kind is bool else kind(text)
        except (ValueError, KeyError):
            raise TreegenError(f"setting --set {item!r}: {text!r} is not a {kind.__name__}") from None
    from treegen.distill import validate_config

    validate_config(DistillConfig(**out))
    return out


def sweep_cells(grid: str, seeds: int, teacher_name: str = "teacher (TD3)", base: dict | None = None):
    """The (row name, overrides, data seed) cells of a grid, in table order; base settings are named in row 1."""
    rows = list(ABLATION if grid == "ablation" else ABLATION[:1])
    if base:
        rows[0] = ("default with " + ", ".join(f"{k}={v}" for k, v in base.items()), {})
    rows = [(teacher_name, {"policy": "teacher"})] + rows
    return [(name, ov, s) for name, ov in rows for s in (range(1) if ov.get("policy") else range(seeds))]


def run_cells(cells, episodes: int, teacher_dir=None, base: dict | None = None, backend: str = "joblib",
              jobs: int = -1, scheduler: str | None = None, plant_id=None) -> list[dict]:
    """Every cell's result, in the cells' order, on the chosen backend."""
    base = dict(base or {})
    args = [({**base, **ov} if not ov.get("policy") else ov, s, episodes, teacher_dir, plant_id) for _, ov, s in cells]
    return map_on_backend(run_cell, args, backend, jobs, scheduler)


def map_on_backend(fn, args: list, backend: str = "joblib", jobs: int = -1, scheduler: str | None = None) -> list:
    """[fn(*a) for a in args] in worker processes of the chosen backend, in the order of args."""
    if backend == "joblib":
        from joblib import Parallel, delayed

        return Parallel(n_jobs=jobs, verbose=0)(delayed(fn)(*a) for a in args)
    if backend == "dask":
        from dask.distributed import Client, LocalCluster

        if scheduler:
            with connect(scheduler) as client:
                return _gather(client, fn, args)
        workers = jobs if jobs > 0 else None
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
                Client(cluster) as client:
            return _gather(client, fn, args)
    raise TreegenError(f"unknown sweep backend {backend!r}; choose one of {', '.join(BACKENDS)}")


SCHEDULER_TIMEOUT_S = 10  # a scheduler that does not answer in this time is an error, not a hang


def check_backend(backend: str, scheduler: str | None) -> None:
    """The backend and the scheduler address (scheme://host:port), checked before any work; no connection yet."""
    if backend not in BACKENDS:
        raise TreegenError(f"unknown sweep backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    if scheduler is not None and backend != "dask":
        raise TreegenError("--scheduler needs --backend dask")
    if backend != "dask":
        return
    try:
        from distributed.comm.addressing import parse_address, parse_host_port
        from distributed.comm.registry import backends
    except ImportError:
        raise TreegenError("--backend dask needs dask.distributed: pip install 'dask[distributed]'") from None
    if scheduler is None:
        return
    what = f"--scheduler {scheduler!r}: not a dask scheduler address such as tcp://10.0.0.5:8786"
    try:
        scheme, location = parse_address(scheduler, strict=False)
        if scheme not in backends:
            raise ValueError(f"unknown scheme {scheme!r} (known: {', '.join(sorted(backends))})")
        if scheme in ("tcp", "tls", "ws", "wss"):
            host, port = parse_host_port(location)
            if not host or any(c.isspace() for c in host) or not 0 < int(port) < 65536:
                raise ValueError(f"host {host!r} or port {port!r} out of range")
    except (ValueError, TypeError) as e:
        raise TreegenError(f"{what} ({e})") from None


def connect(scheduler: str):
    """A dask Client on a running scheduler; one that cannot be reached in SCHEDULER_TIMEOUT_S is a TreegenError."""
    from dask.distributed import Client

    try:
        return Client(scheduler, timeout=SCHEDULER_TIMEOUT_S)
    except (OSError, TimeoutError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise TreegenError(f"--scheduler {scheduler}: no dask scheduler answered in {SCHEDULER_TIMEOUT_S} s ({first})") \
            from None


def _gather(client, fn, args) -> list[dict]:
    # pure=False: equal arguments are still separate cells; gather keeps the submission order
    futures = [client.submit(fn, *a, pure=False) for a in args]
    return client.gather(futures)


def run_sweep(out_dir: Path, grid: str = "ablation", seeds: int = 5, episodes: int = 50, jobs: int = -1,
              teacher_dir=None, backend: str = "joblib", scheduler: str | None = None, base: dict | None = None,
              plant_id=None) -> str:
    """Run the grid, write sweep.json and sweep.md into out_dir, return the markdown table.

    base: DistillConfig overrides applied to every cell under its own (for small test sweeps).
    plant_id: a registered plant other than InvertedPendulum-v5 runs the default-seeds grid only (the ablation's
    rows are the pendulum's: pole_urgency, its perturbations).
    """
    from treegen import jsonio, outputs, plants

    pendulum = plant_id is None or plant_id == plants.DEFAULT_PLANT
    if not pendulum and grid != "default-seeds":
        raise TreegenError(f"--grid {grid}: the ablation's rows are InvertedPendulum-v5's; plant {plant_id} runs "
                           f"--grid default-seeds")

    check_backend(backend, scheduler)
    outputs.check_folder(out_dir, inputs=[teacher_dir])  # before the long work
    kind = str(_teacher(teacher_dir, plant_id).meta.get("kind", "td3"))
    cells = sweep_cells(grid, seeds, f"teacher ({kind.upper()})", base)
    results = run_cells(cells, episodes, teacher_dir, base, backend, jobs, scheduler, None if pendulum else plant_id)
    table: dict = {}
    for (name, ov, s), r in zip(cells, results):
        table.setdefault(name, {"name": name, "overrides": ov, "cells": []})["cells"].append(r)
    doc = jsonio.document("treegen.sweep", {"grid": grid, "seeds": seeds, "episodes": episodes,
                                            "defaults": dataclasses.asdict(DistillConfig(**(base or {}))),
                                            "rows": list(table.values()),
                                            **({} if pendulum else {"plant": plant_id})})
    md = format_markdown(list(table.values()), grid, episodes, None if pendulum else plant_id)
    outputs.write_folder(out_dir, {"sweep.json": jsonio.dumps(doc), "sweep.md": md.encode()}, "treegen sweep",
                         keep_other_outputs=True, inputs=[teacher_dir])
    return md


def format_markdown(rows: list, grid: str, episodes: int, plant_id=None) -> str:
    """The sweep as a markdown table: per seed for default-seeds, per setting for the ablation."""
    if plant_id is not None:  # another plant: its own excursion signals, and action changes where it is discrete
        from treegen.metrics import excursion_keys
        from treegen.plants import get as get_plant

        keys = excursion_keys(plant_id)
        discrete = get_plant(plant_id).action.is_discrete
        lines = [f"| data seed | success | mean return | {' | '.join(keys)} | "
                 f"{'action changes/s' if discrete else 'switches/s (deadband)'} | leaves | depth |",
                 "|---|---|---|" + "---|" * len(keys) + "---|---|---|"]
        for row in rows:
            for c in row["cells"]:
                seed = "teacher" if row["overrides"].get("policy") else str(c["seed"])
                cells = " | ".join(f"{c[k]:.3g}" for k in keys)
                chatter = f"{c['action_changes_per_s']:.1f}" if discrete else \
                    f"{c['sign_switches_per_s']:.1f} ({c['sign_switches_per_s_deadband']:.1f})"
                lines.append(f"| {seed} | {c['success_rate']:.0%} | {c['mean_return']:.1f} | {cells} | {chatter} | "
                             f"{'-' if c['leaves'] is None else c['leaves']} | {'-' if c['depth'] is None else c['depth']} |")
        return "\n".join(lines) + "\n"
    if grid == "default-seeds":
        lines = ["| data seed | success | mean return | max abs theta (rad) | max abs x (m) | "
                 f"switches/s raw (deadband {DEADBAND:g}) | "
                 "leaves | depth |", "|---|---|---|---|---|---|---|---|"]
        for row in rows:
            for c in row["cells"]:
                seed = "teacher" if row["overrides"].get("policy") else str(c["seed"])
                leaves = "-" if c["leaves"] is None else c["leaves"]
                depth = "-" if c["depth"] is None else c["depth"]
                lines.append(f"| {seed} | {c['success_rate']:.0%} | {c['mean_return']:.1f} | {c['max_abs_theta']:.3f} | "
                             f"{c['max_abs_x']:.3f} | {c['sign_switches_per_s']:.1f} "
                             f"({c['sign_switches_per_s_deadband']:.1f}) | {leaves} | {depth} |")
        return "\n".join(lines) + "\n"
    lines = [f"| setting | seeds at 100% ({episodes} episodes) | mean success | leaves | max abs theta (rad) | "
             f"max abs x (m) | switches/s raw (deadband {DEADBAND:g}) |", "|---|---|---|---|---|---|---|"]
    for row in rows:
        cs = row["cells"]
        full = sum(c["success_rate"] == 1.0 for c in cs)
        leaves = [c["leaves"] for c in cs if c["leaves"] is not None]
        mean = lambda key: np.mean([c[key] for c in cs])  # noqa: E731
        median = lambda key: np.median([c[key] for c in cs])  # noqa: E731
        lines.append(f"| {row['name']} | {full}/{len(cs)} | {mean('success_rate'):.1%} | "
                     f"{f'{np.mean(leaves):.0f}' if leaves else '-'} | {median('max_abs_theta'):.3f} | "
                     f"{median('max_abs_x'):.3f} | {mean('sign_switches_per_s'):.1f} "
                     f"({mean('sign_switches_per_s_deadband'):.1f}) |")
    return "\n".join(lines) + "\n\nmax abs theta and x: median over seeds of the largest excursion in any episode.\n"


# --- the plants grid: one row per registered plant, tree against teacher against the published anchors ----------
PLANTS_SEED = 20_000_000  # episode i of the plants grid resets with PLANTS_SEED + i: distillation data and DAgger
# (below 10^7 for data seeds < 100), validation (distill.VALIDATION_SEED and up) and held-out rollouts never reach it
ROBUSTNESS_SEED = 21_000_000  # the ladders' episode i resets with ROBUSTNESS_SEED + i
PLANTS_FORMAT = "treegen.plants-sweep"


def returns_summary(returns, threshold) -> dict:
    """Mean, min and the share of episodes at or above the plant's threshold (None without one)."""
    r = np.asarray(returns, dtype=np.float64)
    return {"mean_return": float(r.mean()), "min_return": float(r.min()),
            "share_at_threshold": None if threshold is None else float(np.mean(r >= threshold))}


def policy_results(act, plant, episodes: int) -> dict:
    """One policy on the plants grid's seeds: returns, success, chatter per output."""
    from treegen.metrics import chatter_by_output, closed_loop_metrics
    from treegen.rollouts import rollout

    traj = rollout(act, episodes, seed=PLANTS_SEED, plant=plant)
    m = closed_loop_metrics(traj, plant.episode_steps, plant=plant)
    return {**returns_summary(traj.rewards, plant.return_to_succeed), "success_rate": m["success_rate"],
            "chatter": chatter_by_output(m, plant)}


def robustness_margins(tree_act, teacher_act, plant, episodes: int):
    """treegen robustness' margins (robustness.run_ladders) of tree and teacher per axis, or "n/a: why"."""
    from treegen.robustness import RobustnessConfig, run_ladders

    if not plant.perturbations:
        return f"n/a: {plant.id} has no perturbation axes"
    try:
        cfg = RobustnessConfig.for_plant(plant.id, episodes=episodes, seed=ROBUSTNESS_SEED)
        tree_l, teacher_l = run_ladders(tree_act, cfg), run_ladders(teacher_act, cfg)
    except (TreegenError, ValueError, KeyError, NotImplementedError) as e:
        return f"n/a: robustness cannot run on {plant.id} ({type(e).__name__}: {str(e).splitlines()[0]})"
    return {a: {"unit": plant.axis(a).unit, "levels": tree_l[a]["levels"], "tree": tree_l[a]["margin"], "tree_saturated": tree_l[a]["saturated"],
                "teacher": teacher_l[a]["margin"], "teacher_saturated": teacher_l[a]["saturated"]} for a in tree_l}


def tree_file_name(plant_id: str) -> str:
    """Where the plants grid writes a plant's distilled tree inside its out folder."""
    return f"trees/{plant_id}.json"


def plant_row(plant_id: str, episodes: int = 100, robustness_episodes: int = 10, base: dict | None = None) -> dict:
    """One plant's row: its shipped teacher and the tree distilled on the plant's recipe (plus base), both run on
    the grid's seeds; a plant without a shipped teacher gets a row that says so."""
    return plant_row_and_tree(plant_id, episodes, robustness_episodes, base)[0]


def plant_row_and_tree(plant_id: str, episodes: int = 100, robustness_episodes: int = 10,
                       base: dict | None = None) -> tuple[dict, bytes | None]:
    """plant_row and the distilled tree's file bytes (None without a shipped teacher)."""
    import time

    from treegen import plants
    from treegen.distill import config_for, config_record, distill
    from treegen.resources import shipped_teacher

    plant = plants.get(plant_id)
    row = {"plant": plant.id, "action": plant.action.describe(), "threshold": plant.return_to_succeed,
           "anchors": [dataclasses.asdict(a) for a in plant.anchors]}
    try:
        folder = shipped_teacher(plant.id)
    except TreegenError as e:
        return {**row, "status": "no shipped teacher", "note": str(e)}, None
    teacher = _teacher(folder, plant.id)
    cfg = config_for(plant, **(base or {}))
    start, cpu = time.perf_counter(), time.process_time()
    tree, info = distill(cfg, teacher, plant)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    tree_r, teacher_r = policy_results(tree.predict, plant, episodes), policy_results(teacher.act, plant, episodes)
    # the file records how it was made, so the row's sha256 (taken below) is the written file's
    tree.provenance = {"source": "treegen sweep --grid plants", "teacher": {"sha256": teacher.digest},
                       "distill": config_record(cfg), "selected_iteration": info.get("selected_iteration")}
    return {**row, "status": "ok", "teacher": {"kind": str(teacher.meta.get("kind", "td3")), "sha256": teacher.digest,
                                               **teacher_r},
            "tree": {"leaves": len(tree.leaves), "depth": tree.depth, "sha256": tree.sha256,
                     "file": tree_file_name(plant.id), **tree_r},
            "robustness": robustness_margins(tree.predict, teacher.act, plant, robustness_episodes),
            "distill": {"config": dataclasses.asdict(cfg), "selected_iteration": info.get("selected_iteration"),
                        "samples": info["samples"], "wall_s": round(wall, 1), "cpu_s": round(cpu, 1)}}, \
        tree.to_bytes()


def run_plants_grid(out_dir: Path, plant_ids=None, episodes: int = 100, robustness_episodes: int = 10,
                    jobs: int = -1, backend: str = "joblib", scheduler: str | None = None,
                    base: dict | None = None) -> str:
    """Every registered plant's row (or plant_ids'), written as plants.json + plants.md into out_dir, each distilled
    tree as trees/<plant>.json beside them; returns the markdown. Wall and CPU times are measured, so they are the only values that differ between runs."""
    from treegen import jsonio, outputs, plants

    check_backend(backend, scheduler)
    outputs.check_folder(out_dir)
    ids = list(plant_ids) if plant_ids else [pid for pid in plants.ids() if plants.get(pid).source == "builtin"]
    cells = map_on_backend(plant_row_and_tree, [(pid, episodes, robustness_episodes, base) for pid in ids], backend,
                           jobs, scheduler)
    rows = [row for row, _ in cells]
    trees = {tree_file_name(row["plant"]): data for row, data in cells if data is not None}
    doc = jsonio.document(PLANTS_FORMAT, {"grid": "plants", "episodes": episodes, "seeds": [PLANTS_SEED,
                                                                                             PLANTS_SEED + episodes - 1],
                                          "robustness": {"episodes": robustness_episodes,
                                                         "seeds": [ROBUSTNESS_SEED,
                                                                   ROBUSTNESS_SEED + robustness_episodes - 1]},
                                          "settings": dict(base or {}), "rows": rows})
    raw = jsonio.dumps(doc)
    md = format_plants_markdown(json.loads(raw))  # the table of the file as written (its keys sorted)
    outputs.write_folder(out_dir, {"plants.json": raw, "plants.md": md.encode(), **trees}, "treegen sweep",
                         keep_other_outputs=True)
    return md


def _num(v, fmt: str = ".1f") -> str:
    return "-" if v is None else format(v, fmt)


def _margins_cell(rob) -> str:
    if isinstance(rob, str):
        return rob
    return "; ".join(f"{a}: {_num(m['tree'], 'g')}{'+' if m['tree_saturated'] else ''} "
                     f"({_num(m['teacher'], 'g')}{'+' if m['teacher_saturated'] else ''}){' ' + m['unit'] if m['unit'] else ''}"
                     for a, m in rob.items())


def format_plants_markdown(doc: dict) -> str:
    """The plants grid as a markdown table (docs/RESULTS.md includes it), its seeds and anchors' sources below."""
    head = ("| plant | teacher | teacher mean / min | tree mean / min | leaves | depth | at or above threshold: "
            "tree (teacher) | tree chatter per output (/s) | robustness margin: tree (teacher) | anchor | "
            "distil s: wall (CPU) |")
    lines = [head, "|" + "---|" * 11]
    sources = {}
    for r in doc["rows"]:
        anchors = "; ".join(f"{a['method']}: {a['number']}" for a in r["anchors"]) or "-"
        for a in r["anchors"]:
            sources.setdefault(a["method"], a["source"])
        if r["status"] != "ok":
            lines.append(f"| {r['plant']} | {r['status']} | - | - | - | - | - | - | - | {anchors} | - |")
            continue
        t, s = r["teacher"], r["tree"]
        share = "-" if s["share_at_threshold"] is None else \
            f"{s['share_at_threshold']:.0%} ({t['share_at_threshold']:.0%}) of >= {r['threshold']:g}"
        chatter = ", ".join(f"{k} {v:.2f}" for k, v in s["chatter"].items())
        lines.append(f"| {r['plant']} | {t['kind']} | {_num(t['mean_return'])} / {_num(t['min_return'])} | "
                     f"{_num(s['mean_return'])} / {_num(s['min_return'])} | {s['leaves']} | {s['depth']} | {share} | "
                     f"{chatter} | {_margins_cell(r['robustness'])} | {anchors} | {r['distill']['wall_s']:.0f} "
                     f"({r['distill']['cpu_s']:.0f}) |")
    e, (a, b) = doc["episodes"], doc["seeds"]
    rob = doc["robustness"]
    notes = [f"Returns over {e} episodes reset with seeds {a}..{b}, which treegen's distillation (data, DAgger, "
             f"validation) and held-out rollouts never use; robustness ladders: {rob['episodes']} episodes per level, seeds "
             f"{rob['seeds'][0]}..{rob['seeds'][1]}; a margin with + passed every level (saturated). Chatter: sign "
             f"switches per second beyond a twentieth of the output's range (box), action changes per second "
             f"(discrete)."]
    notes += [f"{m}: {src}" for m, src in sources.items()]
    return "\n".join(lines) + "\n\n" + "\n".join(f"- {n}" for n in notes) + "\n"
