"""The treegen command: one subcommand per stage; it parses, calls the stage, prints. No logic of its own.

Each stage's block below is owned by that stage; heavy imports happen inside the handlers so --help is fast.
"""

from __future__ import annotations

import argparse
import json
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


def _print_json(obj) -> None:
    print(json.dumps(obj, indent=1, sort_keys=True))


# --- teacher ----------------------------------------------------------------------------------
def _add_teacher(sub) -> None:
    p = sub.add_parser("teacher", help="train or inspect the TD3 teacher")
    tsub = p.add_subparsers(dest="teacher_cmd", required=True)
    t = tsub.add_parser("train", help="train TD3 on InvertedPendulum-v5 until it returns 1000")
    t.add_argument("--out", type=Path, required=True, help="folder for actor.pt, critic.pt, teacher.json")
    t.add_argument("--seed", type=int, default=1)
    t.add_argument("--total-timesteps", type=int, default=200_000)
    t.add_argument("--learning-starts", type=int, default=25_000)
    t.add_argument("--no-progress", action="store_true")
    t.set_defaults(func=_run_teacher_train)
    k = tsub.add_parser("suggest-kd", help="the pole_urgency gain Kd from the teacher's own linear fit")
    k.add_argument("--teacher", type=Path, default=None)
    k.add_argument("--sigma", type=float, default=0.5, help="noise of the rollouts the fit is made on")
    k.add_argument("--seed", type=int, default=0)
    k.set_defaults(func=_run_teacher_suggest_kd)


def _run_teacher_train(a) -> int:
    from treegen.teacher import TD3Config, train

    cfg = TD3Config(seed=a.seed, total_timesteps=a.total_timesteps, learning_starts=a.learning_starts)
    meta = train(cfg, a.out, progress=not a.no_progress)
    print(f"teacher saved to {a.out}: steps {meta['steps']}, solved {meta['solved']}, "
          f"eval returns mean {sum(meta['eval_returns']) / max(1, len(meta['eval_returns'])):.1f}")
    return 0 if meta["solved"] else 1


def _run_teacher_suggest_kd(a) -> int:
    from treegen.features import teacher_linear_fit
    from treegen.plant import OBS_NAMES
    from treegen.teacher import SHIPPED_TEACHER, Teacher

    w, b, kd, n = teacher_linear_fit(Teacher(a.teacher or SHIPPED_TEACHER), sigma=a.sigma, seed=a.seed)
    print("teacher ~ " + " + ".join(f"{c:.4g}*{name}" for c, name in zip(w, OBS_NAMES))
          + f" + {b:.4g}  (least squares on {n} noisy-oracle states, sigma {a.sigma})")
    print(f"suggested Kd = w_theta_dot / w_theta = {kd:.4g} s")
    return 0


# --- distill / evaluate / sweep / pipeline ------------------------------------------------------
def _add_distill(sub) -> None:
    from treegen.distill import DistillConfig, add_config_arguments

    p = sub.add_parser("distill", help="distil the teacher into a decision tree: writes tree.json and metrics.json")
    p.add_argument("--teacher", type=Path, default=None, help="teacher folder (default: the shipped teacher)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--episodes", type=positive_int, default=50, help="closed-loop evaluation episodes")
    add_config_arguments(p, DistillConfig())
    p.set_defaults(func=_run_distill)


def _run_distill(a) -> int:
    from treegen.distill import config_from_args, distill_to_dir

    metrics = distill_to_dir(config_from_args(a), a.teacher, a.out, episodes=a.episodes)
    _print_json(metrics["tree"])
    return 0


def _add_evaluate(sub) -> None:
    p = sub.add_parser("evaluate", help="closed-loop metrics of a tree file (and the teacher beside it)")
    p.add_argument("tree", type=Path)
    p.add_argument("--teacher", type=Path, default=None)
    p.add_argument("--episodes", type=positive_int, default=50)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--report", type=Path, default=None, help="write the metrics as JSON here")
    p.set_defaults(func=_run_evaluate)


def _run_evaluate(a) -> int:
    from treegen.evaluate import evaluate_tree_file, format_table

    result = evaluate_tree_file(a.tree, a.teacher, episodes=a.episodes, seed=a.seed, report=a.report)
    print(format_table(result))
    return 0


def _add_sweep(sub) -> None:
    p = sub.add_parser("sweep", help="the ablation table: feature sets, noise, DAgger, depth, over data seeds")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--seeds", type=positive_int, default=5)
    p.add_argument("--episodes", type=positive_int, default=50)
    p.add_argument("--jobs", type=int, default=-1, help="joblib workers (-1: all cores)")
    p.add_argument("--grid", choices=("ablation", "default-seeds"), default="ablation")
    p.add_argument("--teacher", type=Path, default=None)
    p.set_defaults(func=_run_sweep)


def _run_sweep(a) -> int:
    from treegen.sweep import run_sweep

    table = run_sweep(a.out, grid=a.grid, seeds=a.seeds, episodes=a.episodes, jobs=a.jobs, teacher_dir=a.teacher)
    print(table)
    return 0


def _add_pipeline(sub) -> None:
    p = sub.add_parser("pipeline", help="every stage on defaults into one folder")
    p.add_argument("--out", type=Path, default=Path("out"))
    p.add_argument("--teacher", type=Path, default=None)
    p.add_argument("--episodes", type=positive_int, default=50)
    p.set_defaults(func=_run_pipeline)


def _run_pipeline(a) -> int:
    from treegen.pipeline import run_pipeline

    return run_pipeline(a.out, teacher_dir=a.teacher, episodes=a.episodes)


def _add_explain(sub) -> None:
    p = sub.add_parser("explain", help="the IF-THEN path a tree takes for one state")
    p.add_argument("tree", type=Path)
    p.add_argument("state", help="comma-separated values in the tree's input order, e.g. 0,0.05,0,-0.1")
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
                       "in classes_ (listed in the tree file's provenance).")
    p.add_argument("model", type=Path, help="the .skops file")
    p.add_argument("--out", type=Path, required=True, help="the tree file to write")
    p.add_argument("--inputs", default=None, metavar="A,B,C",
                   help="the inputs' names in the model's column order (default: its feature_names_in_, else x0,x1,...)")
    p.add_argument("--output", default="y", help="the output's name (default %(default)s)")
    p.add_argument("--low", type=float, default=None, help="the output's lower bound (default: the smallest leaf)")
    p.add_argument("--high", type=float, default=None, help="the output's upper bound (default: the largest leaf)")
    p.set_defaults(func=_run_import)


def _run_import(a) -> int:
    from treegen.sklearn_reader import import_model

    if (a.low is None) != (a.high is None):
        raise TreegenError("give both --low and --high, or neither")
    inputs = None if a.inputs is None else [n.strip() for n in a.inputs.split(",")]
    bounds = None if a.low is None else (a.low, a.high)
    tree = import_model(a.model, a.out, inputs=inputs, output=a.output, bounds=bounds)
    print(f"{a.out}: {tree.provenance['source']} with {len(tree.inputs)} inputs {list(tree.inputs)}, "
          f"{len(tree.leaves)} leaves, depth {tree.depth}, output {tree.action_name} in "
          f"[{tree.action_low!r}, {tree.action_high!r}]")
    return 0


# --- export (issue: export) --------------------------------------------------------------------
def _add_export(sub) -> None:
    p = sub.add_parser("export", help="emit the tree as Python, C99 or an FMI 2.0 / 3.0 Co-Simulation FMU")
    p.add_argument("tree", type=Path)
    p.add_argument("--format", choices=("py", "c", "fmu", "fmu3"), required=True,
                   help="py, c, fmu (FMI 2.0 Co-Simulation) or fmu3 (FMI 3.0 Co-Simulation)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--name", default="treegen_controller", help="module name / C prefix / FMU modelIdentifier")
    p.set_defaults(func=_run_export)


def _run_export(a) -> int:
    from treegen.export import export

    for path in export(a.tree, a.format, a.out, name=a.name):
        print(path)
    return 0


# --- verify (issue: verification) -------------------------------------------------------------
def _add_verify(sub) -> None:
    p = sub.add_parser("verify", help="prove or refute the properties of a spec file with Z3")
    p.add_argument("tree", type=Path)
    p.add_argument("--spec", type=Path, action="append", required=True, help="a TOML spec (repeatable)")
    p.add_argument("--report", type=Path, default=None, help="write the JSON report here")
    p.add_argument("--smt2", type=Path, default=None, help="write each query as SMT-LIB2 here")
    p.add_argument("--generated", type=Path, default=None, help="exported sources to validate and replay against")
    p.add_argument("--teacher", type=Path, default=None,
                   help="check every spec against this teacher by sampling (default: the shipped teacher, if present)")
    p.add_argument("--no-teacher", action="store_true", help="skip the teacher sampling")
    p.set_defaults(func=_run_verify)


def _run_verify(a) -> int:
    from treegen.verification import run_verify

    from treegen import plant
    from treegen import tree as tree_mod

    teacher_dir = a.teacher
    plant_inputs = tuple(tree_mod.load(a.tree).inputs) == plant.OBS_NAMES  # the teacher reads the plant's observation
    if a.teacher is not None and not a.no_teacher and not plant_inputs:
        raise TreegenError(f"--teacher: the tree {a.tree} does not read the plant's inputs {list(plant.OBS_NAMES)}, "
                           f"so no teacher can be sampled on it; drop --teacher")
    if teacher_dir is None and not a.no_teacher and plant_inputs:  # an imported tree has no teacher
        shipped = Path(__file__).resolve().parent / "data" / "teacher"
        teacher_dir = shipped if (shipped / "actor.pt").is_file() else None
    act = None
    if teacher_dir is not None and not a.no_teacher:
        from treegen.teacher import Teacher  # torch stays out of treegen.verification: the sampler gets a callable

        act = Teacher(teacher_dir).act
    return run_verify(a, teacher=act, teacher_source=str(teacher_dir) if act else "")


# --- cosim (issue: co-simulation) ---------------------------------------------------------------
def _add_cosim(sub) -> None:
    from treegen import plant

    p = sub.add_parser("cosim", help="run the exported FMU (FMI 2.0 or 3.0) in closed loop with MuJoCo, beside the tree in Python")
    p.add_argument("fmu", type=Path)
    p.add_argument("--tree", type=Path, default=None,
                   help="the tree file the FMU was exported from (default: the one the FMU names by sha256, found "
                        "beside it or as generated/tree.json)")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--steps", type=int, default=plant.EPISODE_STEPS)
    p.add_argument("--seed", type=int, default=1000, help="episode i resets with seed SEED + i")
    p.add_argument("--init-noise", type=float, default=plant.RESET_NOISE,
                   help="half-width of the uniform initial-state box for qpos and qvel (default %(default)s)")
    p.add_argument("--push-time", type=float, default=None, help="push the plant at this time (s) in every episode")
    p.add_argument("--push-force", type=float, default=0.0, help="the push: N on the cart or N m on the pole")
    p.add_argument("--push-on", choices=("cart", "pole"), default="cart")
    p.add_argument("--push-duration", type=float, default=plant.CONTROL_PERIOD,
                   help="how long the push lasts, s (default one control period)")
    p.add_argument("--sensor-noise", default="0", metavar="STD[,STD,STD,STD]",
                   help="std of seeded Gaussian noise on the observation the controllers see (one or one per input)")
    p.add_argument("--teacher", action="store_true", help="run the teacher in the same loop for a comparison row")
    p.add_argument("--teacher-dir", type=Path, default=None, help="the teacher's folder (default: the shipped one)")
    p.add_argument("--report", type=Path, default=None, help="write the results, one row per episode, as JSON here")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=_run_cosim)


def _run_cosim(a) -> int:
    from treegen import tree as tree_mod
    from treegen.cosim import Scenario, cosimulate, find_source_tree, format_table

    try:
        sensor_noise = tuple(float(v) for v in a.sensor_noise.split(","))
    except ValueError:
        raise TreegenError(f"--sensor-noise {a.sensor_noise!r}: expected comma-separated numbers") from None
    scenario = Scenario(episodes=a.episodes, steps=a.steps, seed=a.seed, init_noise=a.init_noise,
                        push_time=a.push_time, push_force=a.push_force, push_on=a.push_on,
                        push_duration=a.push_duration, sensor_noise=sensor_noise)
    tree_path = a.tree if a.tree is not None else find_source_tree(a.fmu)
    teacher, teacher_info = None, None
    if a.teacher or a.teacher_dir is not None:  # torch only when the teacher row is asked for; cosim never imports it
        import torch

        from treegen.teacher import SHIPPED_TEACHER, Teacher

        torch.set_num_threads(1)  # one observation per call: threads cost more than they give (17-28 s vs 4 s)
        t = Teacher(SHIPPED_TEACHER if a.teacher_dir is None else a.teacher_dir)
        teacher = lambda obs: float(t.act(obs[None, :])[0])  # noqa: E731
        teacher_info = {"dir": "shipped" if a.teacher_dir is None else str(a.teacher_dir), "sha256": t.digest}
    result = cosimulate(a.fmu, tree_path, scenario, teacher=teacher, teacher_info=teacher_info,
                        progress=not a.no_progress)
    if a.report is not None:
        try:
            tree_mod.atomic_write(a.report, tree_mod.canonical_json(result))
        except OSError as e:
            raise TreegenError(f"--report {a.report}: cannot write ({e.strerror or e})") from None
    print(format_table(result))
    return 0 if result["match"]["ok"] else 1


# --- report (issue: report) -------------------------------------------------------------------
def _add_report(sub) -> None:
    p = sub.add_parser("report", help="plots, the rule listing and the live decision-path dashboard")
    p.add_argument("tree", type=Path)
    p.add_argument("--out", type=Path, required=True, help="report folder (replaced only if it holds a report)")
    p.add_argument("--teacher", type=Path, default=None, help="teacher folder (default: the shipped teacher)")
    p.add_argument("--episodes", type=int, default=5, help="closed-loop episodes per policy")
    p.add_argument("--steps", type=int, default=1000, help="steps per episode")
    p.add_argument("--seed", type=int, default=1000, help="seed of the first episode")
    p.add_argument("--verify-report", type=Path, default=None, help="a treegen verify --report JSON file to show")
    p.add_argument("--metrics", type=Path, default=None,
                   help="a treegen evaluate --report JSON file for the metrics table (default: from the rollouts)")
    p.set_defaults(func=_run_report)


def _run_report(a) -> int:
    from treegen.report import run_report

    if a.episodes < 1 or a.steps < 1:
        raise TreegenError(f"--episodes and --steps must be at least 1, got {a.episodes} and {a.steps}")

    def collect(tree):  # the teacher needs torch, so it lives here and in evaluate, never in the report
        from treegen.evaluate import collect_traces
        from treegen.teacher import SHIPPED_TEACHER, Teacher

        return collect_traces(tree, Teacher(a.teacher or SHIPPED_TEACHER), episodes=a.episodes, steps=a.steps,
                              seed=a.seed)

    return run_report(a, collect)


class _Parser(argparse.ArgumentParser):
    """argparse with usage mistakes as one line (the usage is one `--help` away)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="treegen", description="Distil a deep-RL policy into a small decision-tree controller you "
                     "can read, verify with Z3, and run anywhere. Each stage is a subcommand; the main job is "
                     "`treegen pipeline`.")
    parser.add_argument("--version", action="version", version=f"treegen {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in (_add_teacher, _add_distill, _add_evaluate, _add_sweep, _add_pipeline, _add_explain,
                _add_import, _add_export, _add_verify, _add_cosim, _add_report):
        add(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (TreegenError, TreeFileError) as e:
        print(f"treegen: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("treegen: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
