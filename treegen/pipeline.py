"""Every stage on defaults into one folder: design the LQR oracle, distil, export (Python, C, FMI 2.0 and 3.0 FMUs),
verify, co-simulate both FMUs, certify the closed loop, measure robustness margins on a pipeline budget, report.

The default teacher is the LQR oracle designed from MuJoCo's linearisation (lqr.PIPELINE_ORACLE, written into
OUT/teacher): the shipped TD3 policy limit-cycles through saturation, and every faithful student of it does too
(docs/RESULTS.md). `oracle="td3"` distils the shipped TD3 policy instead, `oracle="ars"` the shipped linear law ARS
learned in perturbed episodes (resources.ARS_TEACHER); `teacher` names any teacher folder.
Another plant (`plant`) has no LQR oracle: its teacher is `teacher` or the one treegen ships for it, its verify spec
the one the plant names (else OUT/verify-outputs.toml, every output within its bounds, which the pipeline writes),
its certify spec the one it names where it has analytic dynamics; the layout of OUT is the same. `tree` runs every
stage after distill on a given tree file (copied to OUT/tree.json). A stage that does not apply to the plant is
skipped with its reason, logged and recorded in OUT/pipeline.json (written only when something was skipped).

The stages are called as library functions (treegen.stages) with results passed in memory. The whole folder is one
output set: built in a hidden sibling and swapped in at the end, so `--out` holds the previous run or this one.
What the outputs record are final paths (outputs.final_path), never the hidden folder's.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from treegen import jsonio, outputs, plants, resources, stages
from treegen.errors import TreegenError

EXPORT_DIR = "export"
FMI3_DIR = "fmu3"  # inside EXPORT_DIR: the FMI 3.0 FMU has the FMI 2.0 one's file name
TEACHER_DIR = "teacher"
ROBUSTNESS_DIR = "robustness"
OUTPUTS_SPEC = "verify-outputs.toml"  # the bounds spec the pipeline writes for a plant that names no verify spec
RECORD = "pipeline.json"  # the skipped stages and their reasons
ORACLES = ("lqr", "td3", "ars")
CONTROLLER_NAME = "treegen_controller"
CERTIFY_SPEC = "certify-generated.toml"  # what CI holds the default controller to; about 10 s CPU
FMI3_COSIM_EPISODES = 5  # the FMI 3.0 FMU runs the FMI 2.0 one's C code: a short run shows it loads and agrees
# the robustness budget inside the pipeline: 10 episodes a level and a coarser ladder per axis, each keeping the levels
# where the default tree's and the teachers' margins lie (README), so the margins table reads the same in a third
# of the time; `treegen robustness` runs the full ladders
ROBUSTNESS_EPISODES = 10
ROBUSTNESS_LEVELS = {"push": (0.0, 0.4, 0.8, 1.5, 2.5), "sensor_noise": (0.0, 0.01, 0.02, 0.04, 0.06, 0.08),
                     "reset_width": (0.01, 0.05, 0.1, 0.19), "pole_mass": (1.0, 3.0, 8.0, 12.0),
                     "gear": (1.0, 0.6, 0.4, 0.2, 0.1), "cart_damping": (1.0, 20.0, 100.0)}


@dataclass
class PipelineConfig:
    out: Path = Path("out")
    teacher: Path | None = None  # a teacher folder; None: the oracle below
    oracle: str = "lqr"  # with no teacher folder: "lqr" (designed into OUT/teacher), "td3" or "ars" (shipped policies)
    episodes: int = 50  # closed-loop episodes for distill's evaluation and cosim
    robustness_episodes: int = ROBUSTNESS_EPISODES  # episodes per robustness level
    plant: object = None  # a Plant, id, TOML file or module:factory; None: the tree's, the teacher's, else InvertedPendulum-v5
    tree: Path | None = None  # a tree file the stages after distill run on (distill is skipped); None: distil one


@dataclass
class PipelineResult:
    out: Path
    timings: list = field(default_factory=list)  # stages.StageTiming per stage run
    failed: str | None = None  # the stage that came out wrong (a check, not a user mistake), else None
    message: str = ""
    skipped: list = field(default_factory=list)  # (stage, reason) of each stage that does not apply here


def run_pipeline(cfg: PipelineConfig, log=print) -> PipelineResult:
    """Run every stage into cfg.out; a stage whose check fails (verify, cosim) stops it with result.failed set.

    What ran is swapped in even then (it is one consistent run); a user mistake or an interrupt leaves --out as it was.
    """
    stages.check_count(cfg.episodes, "--episodes")
    stages.check_count(cfg.robustness_episodes, "--robustness-episodes")
    out = outputs.check_folder(cfg.out, inputs=[cfg.teacher, cfg.tree])
    if cfg.oracle not in ORACLES:
        raise TreegenError(f"--oracle {cfg.oracle!r}: choose one of {', '.join(ORACLES)}")
    given = _given_tree(cfg.tree, cfg.plant) if cfg.tree is not None else None
    the_plant = stages.resolve_plant(cfg.plant, tree=given, source=str(cfg.tree), teacher=cfg.teacher) \
        if given is not None else stages.resolve_plant(cfg.plant, teacher=cfg.teacher)
    default = the_plant.id == plants.DEFAULT_PLANT
    # the LQR oracle is InvertedPendulum's, and a given tree needs no oracle designed for it
    designed = cfg.teacher is None and cfg.oracle == "lqr" and default and given is None
    teacher_dir = cfg.teacher
    if cfg.teacher is None and cfg.oracle == "ars":
        if not default:
            raise TreegenError(f"--oracle ars: the shipped ARS teacher is {plants.DEFAULT_PLANT}'s, not plant "
                               f"{the_plant.id}'s; give --teacher DIR")
        teacher_dir = resources.ARS_TEACHER
    teacher = None if designed else stages.check_teacher(teacher_dir, the_plant)
    spec = resources.spec_file(the_plant.spec("verify")) if the_plant.spec("verify") else None
    certify_spec, certify_skip = _certify_spec(the_plant)
    the_plant.make_env().close()  # an environment that cannot be made is refused before any stage
    result = PipelineResult(out)

    def skip(name, reason):
        log(f"== {name}: skipped ({reason})")
        result.skipped.append((name, reason))

    def timed(name, fn):
        log(f"== {name}")
        start, cpu = time.perf_counter(), time.process_time()
        value = fn()
        seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
        result.timings.append(stages.StageTiming(name, round(seconds, 3), cpu_seconds=round(cpu, 3)))
        log(f"== {name}: {seconds:.1f} s (CPU {cpu:.1f} s)")
        return value

    def build(work: Path) -> None:
        nonlocal teacher
        exported = work / EXPORT_DIR
        if designed:  # designed beside the work folder (distill owns it), then kept in it as OUT/teacher
            import shutil
            import tempfile

            from treegen import lqr

            with tempfile.TemporaryDirectory(prefix=".treegen-oracle-", dir=work.parent) as tmp:
                timed("teacher lqr", lambda: lqr.write_teacher(lqr.PIPELINE_ORACLE, Path(tmp) / TEACHER_DIR))
                d = timed("distill", lambda: stages.distill(stages.DistillJob(
                    out=work, teacher=Path(tmp) / TEACHER_DIR, episodes=cfg.episodes)))
                shutil.copytree(Path(tmp) / TEACHER_DIR, work / TEACHER_DIR)
            teacher = work / TEACHER_DIR
        elif given is not None:
            skip("distill", f"the tree {cfg.tree} was given")
            (work / "tree.json").write_bytes(given.to_bytes())
            d = stages.DistillResult(work, work / "tree.json", None, {})
        else:
            d = timed("distill", lambda: stages.distill(stages.DistillJob(out=work, teacher=teacher,
                                                                          episodes=cfg.episodes, plant=the_plant)))
        files = {}
        for fmt in ("py", "c", "fmu", "fmu3"):
            r = timed(f"export {fmt}", lambda fmt=fmt: stages.export(stages.ExportConfig(
                tree=d.tree_path, format=fmt, out=exported / FMI3_DIR if fmt == "fmu3" else exported,
                name=CONTROLLER_NAME), log=log))
            files[fmt] = r.paths
        fmu = next(p for p in files["fmu"] if p.suffix == ".fmu")
        fmu3 = next(p for p in files["fmu3"] if p.suffix == ".fmu")
        verify_spec = spec
        if verify_spec is None:  # the plant names none: every output within its bounds, stated here
            verify_spec = work / OUTPUTS_SPEC
            verify_spec.write_text(outputs_spec(the_plant), encoding="utf-8")
            log(f"note: plant {the_plant.id} names no verify spec; {OUTPUTS_SPEC} states every output's bounds")
        v = timed("verify", lambda: stages.verify(stages.VerifyConfig(
            tree=d.tree_path, specs=[verify_spec], report=work / "verify.json", generated=exported,
            teacher=teacher), log=log))
        if not v.ok:  # what ran is still swapped in, so verify.json can be read
            result.failed, result.message = "verify", "; ".join(v.summary_lines())
            return
        c = timed("cosim", lambda: stages.cosim(stages.CosimConfig(
            fmu=fmu, tree=d.tree_path, scenario=_scenario(cfg.episodes, the_plant), report=work / "cosim.json")))
        if not c.ok:
            result.failed, result.message = "cosim", "the FMU and the tree in Python gave different forces"
            return
        c3 = timed("cosim fmu3", lambda: stages.cosim(stages.CosimConfig(
            fmu=fmu3, tree=d.tree_path, scenario=_scenario(min(cfg.episodes, FMI3_COSIM_EPISODES), the_plant),
            report=work / "cosim-fmu3.json")))
        if not c3.ok:
            result.failed, result.message = "cosim fmu3", "the FMI 3.0 FMU and the tree in Python gave different forces"
            return
        certified = None  # the certify result the report shows: only one this run wrote
        if certify_spec is not None:
            try:
                timed("certify", lambda: _certify(d.tree_path, certify_spec, work / "certify.json", log))
                certified = work / "certify.json"
            except TreegenError as e:
                if designed:  # the shipped spec is the default controller's: it must apply to it
                    raise
                skip("certify", f"{certify_spec.name} does not apply to this tree: {e}")
        else:
            skip("certify", certify_skip)
        timed("robustness", lambda: _robustness(d.tree_path, teacher, work / ROBUSTNESS_DIR,
                                                cfg.robustness_episodes, the_plant))
        timed("report", lambda: stages.report(stages.ReportConfig(
            tree=d.tree_path, out=work / "report", teacher=teacher, verify_report=work / "verify.json",
            metrics=d.metrics_path, robustness=work / ROBUSTNESS_DIR,
            certify_report=certified), progress=log))
        if result.skipped:
            record = {"plant": the_plant.id, "tree": None if cfg.tree is None else str(cfg.tree),
                      "verify_spec": str(outputs.final_path(verify_spec)),
                      "skipped": [{"stage": n, "reason": r} for n, r in result.skipped]}
            (work / RECORD).write_bytes(jsonio.dumps(jsonio.document("treegen.pipeline", record)))

    outputs.write_folder(out, build, "treegen pipeline")
    return result


def _given_tree(path: Path, plant=None):
    """A tree file given to run the later stages on: loaded, acting in its plant's action space, reading its
    plant's observation (the closed-loop stages run it there); a TreegenError naming the file otherwise."""
    from treegen import tree as tree_mod

    t = tree_mod.load(path)
    the_plant = stages.resolve_plant(plant, tree=t, source=str(path))
    plants.check_tree_actions(t, str(path))
    if tuple(t.inputs) != the_plant.obs_names:
        raise TreegenError(f"{path}: field 'inputs': {list(t.inputs)} are not plant {the_plant.id}'s observation "
                           f"{list(the_plant.obs_names)}, which the pipeline's closed-loop stages feed it")
    return t


def _certify_spec(the_plant) -> tuple[Path | None, str]:
    """The certify spec the pipeline holds the plant's tree to, or None and why certify does not apply."""
    if the_plant.id == plants.DEFAULT_PLANT:
        return resources.spec_file(CERTIFY_SPEC), ""
    if the_plant.dynamics is None:  # a sampled W (Plant.certify "linearised") is not what the pipeline holds trees to
        why = f": {the_plant.certify.reason}" if the_plant.certify.reason else ""
        return None, (f"plant {the_plant.id} has no analytic dynamics (Plant.dynamics) to certify the closed loop "
                      f"on{why}")
    name = the_plant.spec("certify")
    if name is None:
        return None, f"plant {the_plant.id} names no certify spec"
    return resources.spec_file(name), ""


def outputs_spec(the_plant) -> str:
    """The verify spec of a plant that names none: each output within its bounds, a class within its labels."""
    space = the_plant.action
    if space.is_discrete:
        outs = [{"name": space.names[0], "low": 0.0, "high": float(space.n - 1),
                 "description": f"a class index in 0..{space.n - 1} ({', '.join(space.labels)})"}]
    else:
        outs = [{"name": n, "low": lo, "high": hi, "description": f"within [{lo!r}, {hi!r}]{' ' + u if u else ''}"}
                for n, u, lo, hi in zip(space.names, space.units, space.low, space.high)]
    for o in outs:
        o["low"], o["high"] = repr(float(o["low"])), repr(float(o["high"]))
    return resources.jinja_env().get_template("shared/outputs-spec.toml.j2").render(plant=the_plant.id, outputs=outs)


def _robustness(tree_path: Path, teacher: Path, out: Path, episodes: int = ROBUSTNESS_EPISODES, plant=None) -> None:
    """The plant's severity ladders for the tree beside its teacher, into out/ (robustness.json, .md, .png)."""
    from treegen import robustness

    if plant is None or plant.id == plants.DEFAULT_PLANT:
        cfg = robustness.RobustnessConfig(episodes=episodes, levels=dict(ROBUSTNESS_LEVELS))
    else:
        cfg = robustness.RobustnessConfig.for_plant(plant.id, episodes=episodes)
    robustness.write_output(robustness.robustness([tree_path], cfg, teacher_dir=teacher), out)


def _certify(tree_path: Path, spec: Path, report: Path, log) -> dict:
    """The closed-loop certificates CI holds the default controller to, into report; a line per certificate.

    An outcome other than the spec's `expect` is recorded (each certificate's "ok"), not a stop: the certificates
    describe the controller, and a tree from another teacher is not held to the default one's."""
    from treegen.certify import CertifyConfig, run_certify

    return run_certify(CertifyConfig(spec=spec, tree=tree_path, report=report), emit=log)


def _scenario(episodes: int, plant=None):
    from treegen.cosim import Scenario

    return Scenario(episodes=episodes, plant=plant)
