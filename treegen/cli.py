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
    _add_teacher_lqr(tsub)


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
    p.set_defaults(func=_run_teacher_lqr)


def _run_teacher_lqr(a) -> int:
    from treegen.lqr import LQRConfig, write_teacher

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
    p.add_argument("--episodes", type=positive_int, default=d.episodes, help="episodes per level (default %(default)s)")
    p.add_argument("--steps", type=positive_int, default=d.steps, help="steps per episode (default %(default)s)")
    p.add_argument("--seed", type=int, default=d.seed, help="episode i resets with seed SEED + i at every level")
    p.add_argument("--push-steps", default=",".join(map(str, d.push_steps)), help="steps of the kicks (default %(default)s)")
    p.add_argument("--axes", default=",".join(AXES), help="comma-separated axes (default: all)")
    p.add_argument("--levels", action="append", default=[], metavar="AXIS=V1,V2,...",
                   help="a ladder of your own for one axis, mildest first (repeatable)")
    p.add_argument("--teacher", type=Path, default=None, help="teacher folder run beside (default: the shipped one)")
    p.add_argument("--no-teacher", action="store_true", help="do not run the teacher beside the policy")
    p.add_argument("--jobs", type=int, default=-1, help="policies run in parallel processes (-1: one per core)")
    p.set_defaults(func=_run_robustness)


def _run_robustness(a) -> int:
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
    push_steps = tuple(int(v) for v in floats(a.push_steps, "--push-steps"))
    cfg = RobustnessConfig(episodes=a.episodes, steps=a.steps, seed=a.seed, push_steps=push_steps,
                           axes=tuple(x.strip() for x in a.axes.split(",") if x.strip()), levels=levels)
    check_output_dir(a.out)
    result = robustness(a.policy, cfg, teacher_dir=a.teacher, with_teacher=not a.no_teacher, jobs=a.jobs)
    write_output(result, a.out)
    print(format_table(result))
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
    p.add_argument("--backend", choices=("joblib", "dask"), default="joblib",
                   help="joblib: processes here; dask: dask.distributed (see --scheduler)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a running dask scheduler, e.g. tcp://10.0.0.5:8786 (default: a LocalCluster here)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="a DistillConfig setting applied to every cell, e.g. --set leaves=affine (repeatable)")
    p.set_defaults(func=_run_sweep)


def _run_sweep(a) -> int:
    from treegen.sweep import parse_settings, run_sweep

    table = run_sweep(a.out, grid=a.grid, seeds=a.seeds, episodes=a.episodes, jobs=a.jobs, teacher_dir=a.teacher,
                      backend=a.backend, scheduler=a.scheduler, base=parse_settings(a.set))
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


# --- export (issue: export) --------------------------------------------------------------------
def _add_export(sub) -> None:
    p = sub.add_parser("export", help="emit the tree as Python, C99 or an FMI 2.0 Co-Simulation FMU")
    p.add_argument("tree", type=Path)
    p.add_argument("--format", choices=("py", "c", "fmu"), required=True)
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

    teacher_dir = a.teacher
    if teacher_dir is None and not a.no_teacher:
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

    p = sub.add_parser("cosim", help="run the exported FMU in closed loop with MuJoCo, beside the tree in Python")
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
    from treegen.cosim import run_cosim

    return run_cosim(a)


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
                _add_export, _add_verify, _add_cosim, _add_report, _add_robustness):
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
