"""The treegen command: one subcommand per stage; it maps flags to the stage's config (treegen.stages), calls it,
prints its result. No logic of its own; the only module that sees an argparse Namespace.

Each stage's block below is owned by that stage; heavy imports happen inside the handlers so --help is fast.
"""

from __future__ import annotations

import argparse
import math
import re
import signal
import sys
from pathlib import Path

from treegen import __version__
from treegen.errors import TreegenError
from treegen.tree import TreeFileError


def positive_int(text: str) -> int:
    """An argparse type: a whole number >= 1 (argparse turns the ValueError into a one-line usage error)."""
    value = int(text)
    if value < 1:
        raise ValueError(text)
    return value


positive_int.__name__ = "positive integer"


def seed_int(text: str) -> int:
    """An argparse type: a seed, a whole number in [0, 2^32)."""
    value = int(text)
    if not 0 <= value < 2**32:
        raise ValueError(text)
    return value


seed_int.__name__ = "seed (a whole number in [0, 2^32))"


def workers_int(text: str) -> int:
    """An argparse type: a worker count >= 1, or -1 for all cores."""
    value = int(text)
    if value < 1 and value != -1:
        raise ValueError(text)
    return value


workers_int.__name__ = "worker count (>= 1, or -1 for all cores)"


def nonnegative_float(text: str) -> float:
    """An argparse type: a finite number >= 0."""
    value = float(text)
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(text)
    return value


nonnegative_float.__name__ = "finite number >= 0"


def finite_float(text: str) -> float:
    """An argparse type: a finite number."""
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(text)
    return value


finite_float.__name__ = "finite number"


def _float_list(text: str, option: str) -> tuple[float, ...]:
    """A comma-separated list of numbers given to an option."""
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise TreegenError(f"{option} {text!r}: expected comma-separated numbers") from None


def _print_json(obj) -> None:
    from treegen import jsonio

    sys.stdout.write(jsonio.dumps(obj).decode())  # the one JSON policy, on stdout too: no bare NaN


def _progress(message: str) -> None:
    """A progress line on stderr, so stdout stays the command's result."""
    print(message, file=sys.stderr, flush=True)


TEACHER_HELP = "teacher folder holding teacher.json (default: the shipped teacher)"
PLANT_HELP = ("the plant: a registered id (`treegen plants`), a plant TOML file, or module:factory "
              "(default: the tree file's or teacher's plant, else InvertedPendulum-v5)")


def _add_plant(p) -> None:
    p.add_argument("--plant", default=None, metavar="ID|FILE.toml|module:factory", help=PLANT_HELP)


def _plant(a):
    """The Plant --plant names, or None when it was not given."""
    from treegen import plants

    return plants.resolve(a.plant) if getattr(a, "plant", None) is not None else None


def _command_line(a) -> str:
    """The command as the user typed it (main's argv), for the record an output keeps."""
    import shlex

    return " ".join(["treegen"] + [shlex.quote(str(v)) for v in a.argv])


# --- plants ------------------------------------------------------------------------------------
def _add_plants(sub) -> None:
    p = sub.add_parser("plants", help="list the registered plants with their observation and action spaces")
    _add_plant(p)
    p.set_defaults(func=_run_plants)


def _run_plants(a) -> int:
    from treegen import plants

    for p in ([_plant(a)] if a.plant is not None else plants.registered()):
        print(p.summary())
    return 0


# --- teacher ----------------------------------------------------------------------------------
def _add_teacher(sub) -> None:
    p = sub.add_parser("teacher", help="train, import or inspect a teacher")
    tsub = p.add_subparsers(dest="teacher_cmd", required=True)
    t = tsub.add_parser("train", help="train the CleanRL TD3 on a Box plant (default InvertedPendulum-v5, until it "
                        "returns 1000), or with --algo, Stable-Baselines3 on any plant")
    t.add_argument("--out", type=Path, required=True, help="folder for actor.pt, critic.pt, teacher.json")
    _add_plant(t)
    t.add_argument("--seed", type=seed_int, default=1, help="seed of the networks, the replay and the environment")
    t.add_argument("--total-timesteps", type=positive_int, default=None,
                   help="most environment steps to train (default: the plant's budget, 200000 on InvertedPendulum)")
    t.add_argument("--learning-starts", type=int, default=None,
                   help="random-action steps before learning (default: the plant's, 25000 on InvertedPendulum)")
    t.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    t.add_argument("--caps-temporal", type=nonnegative_float, default=0.0, metavar="LAMBDA_T",
                   help="CAPS smoothness: weight of ||pi(s_t) - pi(s_t+1)|| in the actor loss (default 0: off)")
    t.add_argument("--caps-spatial", type=nonnegative_float, default=0.0, metavar="LAMBDA_S",
                   help="CAPS smoothness: weight of ||pi(s) - pi(s + eps)||, eps ~ N(0, sigma) (default 0: off)")
    t.add_argument("--caps-sigma", type=nonnegative_float, default=0.05, metavar="SIGMA",
                   help="CAPS: std of the spatial term's observation noise, in observation units (default 0.05)")
    t.add_argument("--algo", default=None, help="sac, td3, ppo, dqn or ars: train through Stable-Baselines3 (ars: sb3-contrib) with "
                   "rl-zoo3's hyperparameters for the plant (without it: the CleanRL TD3, on any Box plant)")
    t.add_argument("--steps", type=positive_int, default=None,
                   help="with --algo: environment steps (default: rl-zoo3's n_timesteps for the plant)")
    t.add_argument("--episodes", type=int, default=100,
                   help="with --algo: evaluation episodes written into teacher.json (0: none)")
    t.set_defaults(func=_run_teacher_train)
    i = tsub.add_parser("import", help="a user's policy (SB3 zip, ONNX, torch MLP state_dict) as a teacher folder; "
                        "nothing is unpickled and SB3's load() is never called")
    i.add_argument("model", type=Path, help="MODEL.zip (Stable-Baselines3), MODEL.onnx or MODEL.pt (a state_dict)")
    i.add_argument("--plant", required=True, help="the plant the policy acts on (its spaces are taken from it)")
    i.add_argument("--out", type=Path, required=True, help="teacher folder to write")
    i.add_argument("--algo", default=None, help="SB3 zip: the algorithm that trained it (sac, td3, ppo, dqn, ars)")
    i.add_argument("--activation", default=None, help="SB3 zip: overrides the algorithm's default (relu; tanh for "
                   "ppo); .pt: required (relu, tanh, elu, leaky_relu, silu, gelu, sigmoid)")
    i.add_argument("--arch", type=_int_list, default=None, help=".pt: hidden layer sizes, e.g. 64,64")
    i.add_argument("--output-form", default=None, help=".onnx / .pt: raw (env units), normalized ([-1, 1], "
                   "env = low + (a+1)(high-low)/2) or squashed (tanh, then rescaled); argmax on a discrete plant")
    i.add_argument("--episodes", type=int, default=100, help="evaluation episodes written into teacher.json (0: none)")
    i.set_defaults(func=_run_teacher_import)
    k = tsub.add_parser("suggest-kd", help="the pole_urgency gain Kd from the teacher's own linear fit")
    k.add_argument("--teacher", type=Path, default=None, help=TEACHER_HELP)
    k.add_argument("--sigma", type=nonnegative_float, default=0.5,
                   help="std of the noise on the executed force command of the rollouts the fit is made on")
    k.add_argument("--seed", type=seed_int, default=0, help="seed of those rollouts")
    k.set_defaults(func=_run_teacher_suggest_kd)
    _add_teacher_lqr(tsub)


def _int_list(text: str) -> tuple[int, ...]:
    try:
        sizes = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected whole numbers separated by commas, e.g. 64,64") from None
    if not sizes or any(v < 1 for v in sizes):
        raise argparse.ArgumentTypeError(f"{text!r}: every layer size must be at least 1")
    return sizes


def _print_teacher(r) -> None:
    ev = r.meta.get("evaluation")
    line = f"teacher saved to {r.out}: {r.meta.get('kind')} {r.meta.get('algo') or ''} on {r.meta.get('plant')}"
    if ev:
        met = {True: "met", False: "NOT met", None: "none set"}[ev["threshold_met"]]
        line += (f"; {ev['episodes']} episodes: mean return {ev['mean_return']:.1f}, min {ev['min_return']:.1f} "
                 f"(reward threshold {ev['reward_threshold']}: {met})")
    print(line)


def _run_teacher_import(a) -> int:
    from treegen.stages import TeacherImportConfig, import_teacher

    r = import_teacher(TeacherImportConfig(model=a.model, out=a.out, plant=a.plant, algo=a.algo,
                                           activation=a.activation, arch=a.arch, output_form=a.output_form,
                                           episodes=a.episodes), log=_progress)
    _print_teacher(r)
    return 0


def _run_teacher_train(a) -> int:
    from treegen import plants
    from treegen.stages import SB3TrainConfig, TeacherTrainConfig, train_sb3_teacher, train_teacher

    if a.algo is not None and (a.caps_temporal or a.caps_spatial):
        raise TreegenError("--caps-temporal / --caps-spatial go with the CleanRL TD3 (no --algo); "
                           "Stable-Baselines3 trains without them")
    if a.algo is not None:
        r = train_sb3_teacher(SB3TrainConfig(out=a.out, plant=a.plant or plants.DEFAULT_PLANT, algo=a.algo,
                                             steps=a.steps, seed=a.seed, episodes=a.episodes,
                                             progress=not a.no_progress), log=_progress)
        _print_teacher(r)
        return 0 if r.solved else 1
    if a.steps is not None:
        raise TreegenError("--steps goes with --algo; the CleanRL TD3 trains for --total-timesteps")
    r = train_teacher(TeacherTrainConfig(out=a.out, seed=a.seed, total_timesteps=a.total_timesteps,
                                         learning_starts=a.learning_starts, progress=not a.no_progress,
                                         plant=_plant(a), command=_command_line(a), caps_temporal=a.caps_temporal,
                                         caps_spatial=a.caps_spatial, caps_sigma=a.caps_sigma))
    returns = r.meta.get("eval_returns", [])
    print(f"teacher saved to {r.out}: steps {r.meta.get('steps')}, solved {r.solved}, "
          f"eval returns mean {sum(returns) / max(1, len(returns)):.1f}")
    target = r.meta.get("config", {}).get("target_return")
    return 0 if r.solved or target is None else 1


def _run_teacher_suggest_kd(a) -> int:
    from treegen.stages import SuggestKdConfig, suggest_kd

    r = suggest_kd(SuggestKdConfig(teacher=a.teacher, sigma=a.sigma, seed=a.seed))
    print("teacher ~ " + " + ".join(f"{c:.4g}*{name}" for c, name in zip(r.weights, r.names))
          + f" + {r.bias:.4g}  (least squares on {r.samples} noisy-oracle states, sigma {r.sigma})")
    print(f"suggested Kd = w_theta_dot / w_theta = {r.kd:.4g} s")
    return 0


# --- teacher lqr (robust helper) -------------------------------------------------------------------
def _add_teacher_lqr(tsub) -> None:
    from treegen.lqr import LQRConfig

    d = LQRConfig()
    p = tsub.add_parser("lqr", help="an LQR teacher from MuJoCo's linearisation at the upright equilibrium")
    p.add_argument("--out", type=Path, required=True, help="teacher folder (writes teacher.json)")
    p.add_argument("--q", default=",".join(f"{v:g}" for v in d.q), metavar="Qx,Qtheta,Qxdot,Qthetadot",
                   help="diagonal state weights (default %(default)s)")
    p.add_argument("--r", type=float, default=d.r, help="force weight (default %(default)s)")
    p.add_argument("--eps", type=float, default=d.eps, help="central-difference step (default %(default)s)")
    _add_plant(p)
    p.set_defaults(func=_run_teacher_lqr)


def _run_teacher_lqr(a) -> int:
    from treegen import plants
    from treegen.lqr import LQRConfig, write_teacher

    the_plant = _plant(a)
    if the_plant is not None and the_plant.id != plants.DEFAULT_PLANT:  # lqr.py designs on its MuJoCo model only
        raise TreegenError(f"teacher lqr: the LQR design linearises InvertedPendulum-v5's MuJoCo model; plant "
                           f"{the_plant.id} has none (train one: treegen teacher train --plant {the_plant.id})")
    try:
        q = tuple(float(v) for v in a.q.split(","))
    except ValueError:
        raise TreegenError(f"setting --q={a.q!r}: expected 4 comma-separated numbers") from None
    if len(q) != 4:
        raise TreegenError(f"setting --q={a.q!r}: expected 4 comma-separated numbers, got {len(q)}")
    meta = write_teacher(LQRConfig(q=q, r=a.r, eps=a.eps), a.out)
    print(f"LQR teacher saved to {a.out}: K = {[round(k, 4) for k in meta['K']]} (u = -K (s - x_eq)), "
          f"closed-loop spectral radius {meta['closed_loop_spectral_radius']:.4f}")
    return 0


# --- robustness (robust helper) --------------------------------------------------------------------
def _add_robustness(sub) -> None:
    from treegen.robustness import AXES, RobustnessConfig

    d = RobustnessConfig()
    p = sub.add_parser("robustness", help="severity ladders (pushes, sensor noise, reset width, model edits) and "
                       "the margin on each, beside the teacher")
    p.add_argument("policy", type=Path, nargs="+", help="tree files, exported FMUs or teacher folders (one table)")
    p.add_argument("--out", type=Path, required=True, help="folder for robustness.json, .md and .png")
    _add_plant(p)
    p.add_argument("--episodes", type=positive_int, default=d.episodes, help="episodes per level (default %(default)s)")
    p.add_argument("--steps", type=positive_int, default=None,
                   help=f"steps per episode (default: the plant's episode length, {d.steps} on InvertedPendulum)")
    p.add_argument("--seed", type=seed_int, default=d.seed, help="episode i resets with seed SEED + i at every level")
    p.add_argument("--push-steps", default=None,
                   help=f"steps of the kicks (default: 30%% and 60%% of the episode, {','.join(map(str, d.push_steps))} "
                        f"on InvertedPendulum)")
    p.add_argument("--axes", default=None, help=f"comma-separated axes (default: all the plant's; {','.join(AXES)} "
                   f"on InvertedPendulum)")
    p.add_argument("--levels", action="append", default=[], metavar="AXIS=V1,V2,...",
                   help="a ladder of your own for one axis, mildest first: strictly increasing (gear: strictly "
                        "decreasing) (repeatable)")
    p.add_argument("--teacher", type=Path, default=None, help="teacher folder run beside (default: the shipped one)")
    p.add_argument("--no-teacher", action="store_true", help="do not run the teacher beside the policy")
    p.add_argument("--jobs", type=workers_int, default=-1, help="policies run in parallel processes (-1: one per core)")
    p.set_defaults(func=_run_robustness)


def _run_robustness(a) -> int:
    from treegen import plants
    from treegen.robustness import RobustnessConfig, check_output_dir, format_table, robustness, write_output

    def floats(text, what):
        try:
            return tuple(float(v) for v in text.split(",") if v.strip())
        except ValueError:
            raise TreegenError(f"setting {what}={text!r}: expected comma-separated numbers") from None

    levels = {}
    for item in a.levels:
        axis, sep, values = item.partition("=")
        if not sep:
            raise TreegenError(f"setting --levels={item!r}: expected AXIS=V1,V2,...")
        levels[axis.strip()] = floats(values, f"--levels {axis}")
    from treegen import resources
    from treegen.stages import policies_plant

    the_plant = policies_plant(a.policy, a.plant)
    given = {"episodes": a.episodes, "seed": a.seed, "levels": levels}
    if a.steps is not None:
        given["steps"] = a.steps
    if a.push_steps is not None:
        try:
            given["push_steps"] = tuple(int(v) for v in a.push_steps.split(",") if v.strip())
        except ValueError:
            raise TreegenError(f"setting --push-steps={a.push_steps!r}: expected comma-separated whole numbers") from None
    if a.axes is not None:
        given["axes"] = tuple(x.strip() for x in a.axes.split(",") if x.strip())
    cfg = RobustnessConfig.for_plant(the_plant.id, **given)
    teacher = a.teacher
    if teacher is None and not a.no_teacher and the_plant.id != plants.DEFAULT_PLANT:  # robustness finds its own
        teacher = resources.shipped_teacher(the_plant.id)
    inputs = (*a.policy, teacher)
    check_output_dir(a.out, inputs)
    result = robustness(a.policy, cfg, teacher_dir=teacher, with_teacher=not a.no_teacher, jobs=a.jobs)
    write_output(result, a.out, inputs)
    print(format_table(result))
    return 0


# --- distill / evaluate / sweep / pipeline ------------------------------------------------------
DISTILL_HELP = {
    "seed": "data seed: rollouts, resampling and the tree's tie-breaking",
    "features": "feature set the tree splits on",
    "kd": "the pole_urgency gain Kd in theta + Kd*theta_dot, s",
    "max_depth": "deepest tree allowed",
    "min_samples_leaf": "fewest samples in a leaf",
    "rollout_episodes": "noisy oracle rollouts (and DAgger rollouts per round)",
    "rollout_steps": "steps per rollout",
    "sigma": "std of the Gaussian noise on each executed output (a discrete plant: the probability of a random action)",
    "init_noise": "half-width of the uniform initial-state box",
    "emphasis_seconds": "the first seconds of each episode, which weigh more",
    "emphasis_weight": "how much more they weigh (> 0)",
    "dagger_iters": "most DAgger rounds (0: off)",
    "viper": "VIPER's Q-weighted resampling",
    "q_grid": "forces on which the critic's Q range is measured (VIPER)",
    "validation_episodes": "closed-loop episodes that pick the best DAgger iterate",
}


def _add_distill(sub) -> None:
    import dataclasses

    from treegen.distill import DistillConfig, add_config_arguments

    p = sub.add_parser("distill", help="distil the teacher into a decision tree: writes tree.json and metrics.json")
    p.add_argument("--teacher", type=Path, default=None, help=TEACHER_HELP)
    _add_plant(p)
    p.add_argument("--out", type=Path, required=True, help="folder for tree.json and metrics.json (one set)")
    p.add_argument("--episodes", type=positive_int, default=50, help="closed-loop evaluation episodes")
    add_config_arguments(p, DistillConfig())
    fields = {f.name for f in dataclasses.fields(DistillConfig)}
    for action in p._actions:
        if action.dest in fields:
            if action.dest == "seed":
                action.type = seed_int
            shown = getattr(action, "shown_default", None)
            default = f" (default {shown}, or the plant's recipe)" if shown is not None else ""
            action.help = DISTILL_HELP.get(action.dest, f"DistillConfig.{action.dest}") + default
    p.set_defaults(func=_run_distill)


def _run_distill(a) -> int:
    import dataclasses

    from treegen.distill import DistillConfig, config_for
    from treegen.stages import DistillJob, distill, resolve_plant

    the_plant = resolve_plant(a.plant, teacher=a.teacher)
    cfg = config_for(the_plant, **{f.name: getattr(a, f.name) for f in dataclasses.fields(DistillConfig)})
    r = distill(DistillJob(out=a.out, config=cfg, teacher=a.teacher, episodes=a.episodes, plant=the_plant),
                log=_progress)
    _print_json(r.metrics["tree"])
    return 0


def _add_evaluate(sub) -> None:
    p = sub.add_parser("evaluate", help="closed-loop metrics of a tree file (and the teacher beside it)")
    p.add_argument("tree", type=Path, help="the tree file")
    p.add_argument("--teacher", type=Path, default=None, help=TEACHER_HELP)
    _add_plant(p)
    p.add_argument("--episodes", type=positive_int, default=50, help="closed-loop episodes per policy")
    p.add_argument("--seed", type=seed_int, default=1000, help="episode i resets with seed SEED + i")
    p.add_argument("--report", type=Path, default=None, help="write the metrics as JSON here")
    p.set_defaults(func=_run_evaluate)


def _run_evaluate(a) -> int:
    from treegen.evaluate import format_table
    from treegen.stages import EvaluateConfig, evaluate

    r = evaluate(EvaluateConfig(tree=a.tree, teacher=a.teacher, episodes=a.episodes, seed=a.seed, report=a.report,
                                plant=a.plant), log=_progress)
    print(format_table(r.metrics))
    return 0


def _add_sweep(sub) -> None:
    p = sub.add_parser("sweep", help="the ablation table: feature sets, noise, DAgger, depth, over data seeds")
    p.add_argument("--out", type=Path, required=True, help="folder for sweep.json and sweep.md (one set)")
    p.add_argument("--seeds", type=positive_int, default=5, help="data seeds per setting")
    p.add_argument("--episodes", type=positive_int, default=None,
                   help="closed-loop episodes per cell (default 50; --grid plants: 100 per policy)")
    p.add_argument("--jobs", type=workers_int, default=-1,
                   help="workers: joblib processes or dask LocalCluster workers (-1: all cores)")
    p.add_argument("--grid", choices=("ablation", "default-seeds", "plants"), default="ablation",
                   help="which settings; plants: one row per registered plant, its shipped teacher and recipe, "
                        "into plants.json and plants.md")
    p.add_argument("--teacher", type=Path, default=None, help=TEACHER_HELP)
    p.add_argument("--plant", default=None, metavar="ID",
                   help="a registered plant (default: the teacher's); plants other than InvertedPendulum-v5 run "
                        "--grid default-seeds")
    p.add_argument("--backend", choices=("joblib", "dask"), default="joblib",
                   help="joblib: processes here; dask: dask.distributed (see --scheduler)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a running dask scheduler, e.g. tcp://10.0.0.5:8786 (default: a LocalCluster here)")
    p.add_argument("--cluster", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="run on dask: a running scheduler's address, or a LocalCluster here when none is given "
                        "(--backend dask [--scheduler ADDRESS])")
    p.add_argument("--robustness-episodes", type=positive_int, default=10,
                   help="--grid plants: episodes per robustness level")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="a DistillConfig setting applied to every cell, e.g. --set leaves=affine (repeatable)")
    p.set_defaults(func=_run_sweep)


def _run_sweep(a) -> int:
    from treegen.stages import SweepConfig, sweep
    from treegen.sweep import parse_settings

    backend, scheduler = a.backend, a.scheduler
    if a.cluster is not None:
        if a.scheduler is not None:
            raise TreegenError("--cluster ADDRESS and --scheduler ADDRESS name the same thing; give one")
        backend, scheduler = "dask", None if a.cluster == "local" else a.cluster
    episodes = a.episodes if a.episodes is not None else 100 if a.grid == "plants" else 50
    r = sweep(SweepConfig(out=a.out, seeds=a.seeds, episodes=episodes, jobs=a.jobs, grid=a.grid, teacher=a.teacher,
                          backend=backend, scheduler=scheduler, settings=parse_settings(a.set), plant=a.plant,
                          robustness_episodes=a.robustness_episodes), log=_progress)
    print(r.table)
    return 0


def _add_pipeline(sub) -> None:
    p = sub.add_parser("pipeline", help="every stage on defaults into one folder")
    p.add_argument("--out", type=Path, default=Path("out"), help="the output folder, swapped in whole at the end")
    p.add_argument("--oracle", choices=("lqr", "td3", "ars"), default="lqr",
                   help="with no --teacher: lqr (the LQR oracle designed from MuJoCo into OUT/teacher, the default), "
                        "td3 (the shipped TD3 policy) or ars (the shipped linear law ARS learned in perturbed episodes)")
    p.add_argument("--teacher", type=Path, default=None, help="a teacher folder (overrides --oracle)")
    p.add_argument("--tree", type=Path, default=None,
                   help="a tree file to run every stage after distill on (distill is skipped; its plant is the "
                        "tree's, its teacher --teacher or the plant's shipped one)")
    _add_plant(p)
    p.add_argument("--episodes", type=positive_int, default=50, help="closed-loop episodes for evaluate and cosim")
    p.add_argument("--robustness-episodes", type=positive_int, default=None,
                   help="episodes per robustness level (default 10, on a coarser ladder than `treegen robustness`)")
    p.set_defaults(func=_run_pipeline)


def _run_pipeline(a) -> int:
    from treegen.pipeline import PipelineConfig, run_pipeline

    cfg = PipelineConfig(out=a.out, teacher=a.teacher, oracle=a.oracle, episodes=a.episodes, plant=a.plant,
                         tree=a.tree)
    if a.robustness_episodes is not None:
        cfg.robustness_episodes = a.robustness_episodes
    r = run_pipeline(cfg, log=_progress)
    for stage, reason in r.skipped:
        print(f"skipped {stage}: {reason}")
    if r.failed:
        print(f"pipeline stopped at {r.failed}: {r.message}")
        return 1
    print(f"done: open {r.out / 'report' / 'index.html'}")
    return 0


def _add_explain(sub) -> None:
    p = sub.add_parser("explain", help="the IF-THEN path a tree takes for one state")
    p.add_argument("tree", type=Path, help="the tree file")
    p.add_argument("state", help="comma-separated values in the tree's input order, e.g. 0,0.05,0,-0.1 "
                                 "(a leading minus works: -0.1,0,0,0)")
    # "-0.1,0,0,0" is a state, not an option: widen argparse's idea of a negative number to number lists
    p._negative_number_matcher = re.compile(r"^-(\d+\.?\d*|\.\d+|inf|nan)([eE][-+]?\d+)?(,.*)?$", re.I)
    p.set_defaults(func=_run_explain)


def _run_explain(a) -> int:
    from treegen import tree as tree_mod

    t = tree_mod.load(a.tree)
    try:
        state = [float(v) for v in a.state.split(",")]
    except ValueError:
        raise TreegenError(f"state {a.state!r}: expected {len(t.inputs)} comma-separated numbers") from None
    if len(state) != len(t.inputs):
        raise TreegenError(f"state {a.state!r}: expected {len(t.inputs)} values {list(t.inputs)}, got {len(state)}")
    for step in t.decision_path(state):
        if step.get("leaf") and "law" in step:
            _print_law(t, step)
        elif step.get("leaf"):
            print(f"THEN {t.action_name} = {step['value']!r}   (leaf {step['node']})")
        else:
            op = {"<=": "<=", ">": ">", "missing": "is NaN ->"}[step["test"]]
            print(f"IF {step['feature']} = {step['value']!r} {op} {step['threshold']!r}   (node {step['node']}, "
                  f"{step['branch']})")
    return 0


def _print_law(t, step: dict) -> None:
    """An affine leaf: its law, then each term's contribution coefficient * feature value, the sum, the clip."""
    print(f"THEN {t.action_name} = {t.leaf_formula(step['node'])} = {step['value']!r}   (leaf {step['node']})")
    rows = [("bias", "", "", repr(step["bias"]))]
    rows += [(term["feature"], repr(term["coefficient"]), repr(term["feature_value"]), repr(term["contribution"]))
             for term in step["law"]]
    rows.append(("law (the sum, in order)", "", "", repr(step["unclipped"])))
    widths = [max(len(r[i]) for r in rows + [("term", "coefficient", "value", "contribution")]) for i in range(4)]
    for r in [("term", "coefficient", "value", "contribution")] + rows:
        print("    " + "  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths))))
    clipped = {"low": f"below the bounds: clipped to {t.action_low!r}",
               "high": f"above the bounds: clipped to {t.action_high!r}",
               "nan": f"NaN: the leaf's bias clipped to the bounds, {step['value']!r}"}.get(step["clipped"])
    print(f"    {clipped or 'within the bounds: the law itself'}")


# --- import (issue 14: a user's own scikit-learn tree) -----------------------------------------------------------
def _add_import(sub) -> None:
    p = sub.add_parser("import", help="read your own fitted scikit-learn tree (a skops file) into a tree file",
                       description="Read a fitted DecisionTreeRegressor or DecisionTreeClassifier saved with "
                       "skops.io.dump (never a pickle) into a treegen tree file. A classifier's output is its "
                       "predicted class: the label itself when every label is a number, else the label's position "
                       "in classes_ (listed in the tree file's provenance); with --discrete, a class tree. A "
                       "regressor fitted on a 2-D y gives one action per column. Ensembles (RandomForest, "
                       "GradientBoosting, ...) are refused: only single trees are supported.")
    p.add_argument("model", type=Path, help="the .skops file")
    p.add_argument("--out", type=Path, required=True, help="the tree file to write")
    p.add_argument("--inputs", default=None, metavar="A,B,C",
                   help="the inputs' names in the model's column order (default: its feature_names_in_, else x0,x1,...)")
    p.add_argument("--output", default="y", metavar="NAME[,NAME...]",
                   help="the output's name (default %(default)s; a multi-output regressor: one name per output, "
                        "default y0,y1,...)")
    p.add_argument("--discrete", action="store_true",
                   help="a classifier as a class tree: each leaf the index of a class, labelled by it")
    p.add_argument("--low", type=float, default=None, help="the output's lower bound (default: the smallest leaf)")
    p.add_argument("--high", type=float, default=None, help="the output's upper bound (default: the largest leaf)")
    p.set_defaults(func=_run_import)


def _run_import(a) -> int:
    from treegen.sklearn_reader import import_model

    if (a.low is None) != (a.high is None):
        raise TreegenError("give both --low and --high, or neither")
    inputs = None if a.inputs is None else [n.strip() for n in a.inputs.split(",")]
    bounds = None if a.low is None else (a.low, a.high)
    tree = import_model(a.model, a.out, inputs=inputs, output=a.output, bounds=bounds, discrete=a.discrete)
    if tree.is_scalar:
        what = f"output {tree.action_name} in [{tree.action_low!r}, {tree.action_high!r}]"
    elif tree.is_discrete:
        what = f"classes {tree.action_name} {list(tree.labels)}"
    else:
        what = "outputs " + ", ".join(f"{o.name} in [{o.low!r}, {o.high!r}]" for o in tree.actions)
    print(f"{a.out}: {tree.provenance['source']} with {len(tree.inputs)} inputs {list(tree.inputs)}, "
          f"{len(tree.leaves)} leaves, depth {tree.depth}, {what}")
    return 0


# --- export (issue: export) --------------------------------------------------------------------
def _add_export(sub) -> None:
    p = sub.add_parser("export", help="emit the tree as Python, C99 or an FMI 2.0 / 3.0 Co-Simulation FMU")
    p.add_argument("tree", type=Path, help="the tree file")
    p.add_argument("--format", choices=("py", "c", "fmu", "fmu3"), required=True,
                   help="what to emit: py, c, fmu (FMI 2.0 Co-Simulation) or fmu3 (FMI 3.0 Co-Simulation)")
    p.add_argument("--out", type=Path, required=True,
                   help="folder for the files (a folder treegen owns; other formats exported there are kept)")
    p.add_argument("--name", default="treegen_controller", help="module name / C prefix / FMU modelIdentifier")
    p.add_argument("--comments", choices=("minimal", "rules"), default="minimal",
                   help="minimal (default): the code alone; rules: each node's and leaf's rule beside its code, plus "
                        "<name>_rule(node) in C (generated/ is exported this way)")
    p.set_defaults(func=_run_export)


def _run_export(a) -> int:
    from treegen.stages import ExportConfig, export

    cfg = ExportConfig(tree=a.tree, format=a.format, out=a.out, name=a.name, comments=a.comments)
    for path in export(cfg, log=_progress).paths:
        print(path)
    return 0


# --- verify (issue: verification) -------------------------------------------------------------
def _add_verify(sub) -> None:
    p = sub.add_parser("verify", help="prove or refute the properties of a spec file with Z3")
    p.add_argument("tree", type=Path, help="the tree file")
    p.add_argument("--spec", type=Path, action="append", default=[],
                   help="a TOML spec (repeatable; default: the spec the tree's plant names, e.g. verify/default.toml)")
    _add_plant(p)
    p.add_argument("--report", type=Path, default=None, help="write the JSON report here")
    p.add_argument("--smt2", type=Path, default=None,
                   help="a folder for each query as SMT-LIB2 (new, empty, or one an earlier --smt2 wrote)")
    p.add_argument("--generated", type=Path, default=None, help="exported sources to validate and replay against")
    p.add_argument("--teacher", type=Path, default=None,
                   help="check every spec against this teacher by sampling (default: the shipped teacher, if present)")
    p.add_argument("--no-teacher", action="store_true", help="skip the teacher sampling")
    p.set_defaults(func=_run_verify)


def _run_verify(a) -> int:
    from treegen.stages import VerifyConfig, verify

    r = verify(VerifyConfig(tree=a.tree, specs=a.spec, report=a.report, smt2=a.smt2, generated=a.generated,
                            teacher=a.teacher, check_teacher=not a.no_teacher, plant=a.plant))
    for line in r.summary_lines():
        print(line)
    return 0 if r.ok else 1


# --- cosim (issue: co-simulation) ---------------------------------------------------------------
def _add_cosim(sub) -> None:
    from treegen.cosim.scenario import Scenario

    p = sub.add_parser("cosim", help="run the exported FMU (FMI 2.0 or 3.0) in closed loop with its plant, beside the tree")
    p.add_argument("fmu", type=Path, help="the .fmu file")
    p.add_argument("--tree", type=Path, default=None,
                   help="the tree file the FMU was exported from (default: the one the FMU names by sha256, found "
                        "beside it or as generated/tree.json)")
    p.add_argument("--episodes", type=positive_int, default=50, help="closed-loop episodes")
    _add_plant(p)
    p.add_argument("--steps", type=positive_int, default=None,
                   help="steps per episode (default: the plant's episode length, 1000 on InvertedPendulum)")
    p.add_argument("--seed", type=seed_int, default=1000, help="episode i resets with seed SEED + i")
    p.add_argument("--init-noise", type=nonnegative_float, default=Scenario.init_noise,
                   help="half-width of the uniform initial-state box for qpos and qvel (default %(default)s)")
    p.add_argument("--push-time", type=finite_float, default=None, help="push the plant at this time (s) in every episode")
    p.add_argument("--push-force", type=finite_float, default=0.0,
                   help="the push: N on the cart or N m on the pole (a force, not the command u)")
    p.add_argument("--push-on", choices=("cart", "pole"), default="cart", help="what the push acts on")
    p.add_argument("--push-duration", type=float, default=None,
                   help="how long the push lasts, s (default one control period)")
    p.add_argument("--sensor-noise", default="0", metavar="STD[,STD,STD,STD]",
                   help="std of seeded Gaussian noise on the observation the controllers see (one or one per input)")
    p.add_argument("--teacher", action="store_true", help="run the teacher in the same loop for a comparison row")
    p.add_argument("--teacher-dir", type=Path, default=None, help="the teacher's folder (default: the shipped one)")
    p.add_argument("--report", type=Path, default=None, help="write the results, one row per episode, as JSON here")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=_run_cosim)


def _run_cosim(a) -> int:
    from treegen import cosim as cosim_mod
    from treegen.stages import CosimConfig, check_seed, cosim, cosim_plant

    check_seed(a.seed, span=a.episodes)  # before the FMU is opened to find its plant
    the_plant = cosim_plant(a.fmu, a.tree, a.plant)
    scenario = cosim_mod.Scenario(episodes=a.episodes, steps=a.steps, seed=a.seed, init_noise=a.init_noise,
                                  push_time=a.push_time, push_force=a.push_force, push_on=a.push_on,
                                  push_duration=a.push_duration,
                                  sensor_noise=_float_list(a.sensor_noise, "--sensor-noise"), plant=the_plant)
    r = cosim(CosimConfig(fmu=a.fmu, tree=a.tree, scenario=scenario, teacher=a.teacher, teacher_dir=a.teacher_dir,
                          report=a.report, progress=not a.no_progress))
    print(cosim_mod.format_table(r.result))
    return 0 if r.ok else 1


# --- report (issue: report) -------------------------------------------------------------------
def _add_report(sub) -> None:
    p = sub.add_parser("report", help="plots, the rule listing and the live decision-path dashboard")
    p.add_argument("tree", type=Path, help="the tree file")
    p.add_argument("--out", type=Path, required=True,
                   help="report folder (new, empty, or an earlier report; a folder with your files is refused)")
    p.add_argument("--teacher", type=Path, default=None, help=TEACHER_HELP)
    _add_plant(p)
    p.add_argument("--episodes", type=positive_int, default=5, help="closed-loop episodes per policy")
    p.add_argument("--steps", type=positive_int, default=None,
                   help="steps per episode (default: the plant's episode length, 1000 on InvertedPendulum)")
    p.add_argument("--seed", type=seed_int, default=1000, help="seed of the first episode")
    p.add_argument("--verify-report", type=Path, default=None, help="a treegen verify --report JSON file to show")
    p.add_argument("--metrics", type=Path, default=None,
                   help="a treegen evaluate --report JSON file for the metrics table (default: from the rollouts)")
    p.add_argument("--robustness", type=Path, default=None,
                   help="a treegen robustness --out folder (or its robustness.json) for the margins table and plot")
    p.add_argument("--certify-report", type=Path, default=None,
                   help="a treegen certify --report JSON file: its table and the certified region over the phase "
                        "portrait (default: certify.json beside the tree, when it certifies this tree)")
    p.set_defaults(func=_run_report)


def _run_report(a) -> int:
    from treegen.stages import ReportConfig, report

    r = report(ReportConfig(tree=a.tree, out=a.out, teacher=a.teacher, episodes=a.episodes, steps=a.steps,
                            seed=a.seed, verify_report=a.verify_report, metrics=a.metrics,
                            robustness=a.robustness, plant=a.plant, certify_report=a.certify_report),
                   progress=_progress)
    print(r.index)
    return 0


# --- certify (issue 13: closed-loop certificates) -------------------------------------------------------------
def _add_certify(sub) -> None:
    p = sub.add_parser("certify", help="closed-loop certificates (invariant set, reachability) with MuJoCo "
                       "falsification")
    p.add_argument("tree", type=Path, nargs="?", default=None, help="tree file (leave out with --lqr)")
    p.add_argument("--lqr", action="store_true", help="certify the plant's own LQR law instead (the reference)")
    p.add_argument("--spec", type=Path, default=None,
                   help="a certify TOML spec (default: the tree's plant's, verify/certify-default.toml on InvertedPendulum)")
    p.add_argument("--report", type=Path, default=None, help="write the JSON report here")
    _add_plant(p)
    p.set_defaults(func=_run_certify)


def _run_certify(a) -> int:
    from treegen.certify import CertifyConfig, run_certify

    if (a.tree is None) == (not a.lqr):
        raise TreegenError("give a tree file or --lqr (exactly one)")
    spec = a.spec
    if spec is None and a.tree is not None:  # the tree's plant names its certificates
        from treegen import tree as tree_mod
        from treegen.stages import resolve_plant

        the_plant = resolve_plant(a.plant, tree_mod.load(a.tree), str(a.tree))
        name = the_plant.spec("certify")
        if name is None:
            why = the_plant.certify.reason or "no certify spec ships for it"
            raise TreegenError(f"no dynamics for certificates for plant {the_plant.id} yet ({why}); give --spec")
        from treegen import resources

        spec = resources.spec_file(name)
    report = run_certify(CertifyConfig(spec=spec, tree=a.tree, report=a.report, plant=a.plant))
    return 0 if all(c["ok"] for c in report["certificates"]) else 1


class _Parser(argparse.ArgumentParser):
    """argparse with usage mistakes as one line (the usage is one `--help` away)."""

    def error(self, message):
        # one prefix for every mistake, usage or not: `treegen: error: ...`
        self.exit(2, f"treegen: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="treegen", description="Distil a deep-RL policy into a small decision-tree controller you "
                     "can read, verify with Z3, and run anywhere. Each stage is a subcommand; the main job is "
                     "`treegen pipeline`.")
    parser.add_argument("--version", action="version", version=f"treegen {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in (_add_plants, _add_teacher, _add_distill, _add_evaluate, _add_sweep, _add_pipeline, _add_explain,
                _add_import, _add_export, _add_verify, _add_cosim, _add_report, _add_robustness, _add_certify):
        add(sub)
    return parser


def _terminate(signum, frame):
    raise SystemExit(128 + signum)  # unwinds like Ctrl-C: temp outputs are removed, compilers are stopped


def main(argv=None) -> int:
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args = parser.parse_args(argv)
        args.argv = argv
    except SystemExit as e:  # a usage error (already printed as one line) or --help / --version
        return e.code if isinstance(e.code, int) else 2
    previous = signal.getsignal(signal.SIGTERM)
    try:
        signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread: leave SIGTERM alone
        previous = None
    try:
        return int(args.func(args) or 0)
    except (TreegenError, TreeFileError) as e:
        print(f"treegen: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("treegen: interrupted", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
