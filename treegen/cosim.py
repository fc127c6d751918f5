"""Co-simulation: the exported FMU, loaded with fmpy, controls MuJoCo InvertedPendulum-v5, beside the tree in Python.

Each control step the plant's observation goes into the FMU's inputs, the FMU advances one control period and its
output drives the plant. The same loop runs the tree (and, on request, the teacher) on the same seeds; the FMU must
reproduce the tree exactly: every action on every state it saw, and so the whole trajectory.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import re
import shutil
import sys
import tempfile
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from treegen import plant
from treegen import tree as tree_mod
from treegen.errors import TreegenError
from treegen.evaluate import DEADBAND, EVAL_SEED, closed_loop_metrics, format_cell, sign_switches_per_s
from treegen.rollouts import Trajectories

PUSH_DOF = {"cart": 0, "pole": 1}  # index into qfrc_applied: the slider's force (N), the hinge's torque (N m)
SENSOR_NOISE_STREAM = 104_729  # second word of the sensor-noise seed, so it never shares a stream with the reset
METRICS = ("success_rate", "mean_return", "max_abs_theta", "max_abs_x", "sign_switches_per_s",
           "sign_switches_per_s_deadband")


class FmuError(TreegenError):
    """An FMU that cannot be used: the message names the file and what is wrong with it."""


# --- the scenario ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Scenario:
    """What every policy faces: seeds, episode length, initial-state box, an optional push, sensor noise."""

    episodes: int = 50
    steps: int = plant.EPISODE_STEPS
    seed: int = EVAL_SEED
    init_noise: float = plant.RESET_NOISE
    push_time: float | None = None  # s after the reset
    push_force: float = 0.0  # N on the cart, or N m on the pole's hinge
    push_on: str = "cart"
    push_duration: float = plant.CONTROL_PERIOD
    sensor_noise: tuple[float, ...] = (0.0,)  # std of Gaussian noise per observation (one value: all of them)

    def __post_init__(self):
        if self.episodes < 1:
            raise TreegenError(f"--episodes must be at least 1, got {self.episodes}")
        if self.steps < 1:
            raise TreegenError(f"--steps must be at least 1, got {self.steps}")
        if not (math.isfinite(self.init_noise) and self.init_noise >= 0):
            raise TreegenError(f"--init-noise must be a finite number >= 0, got {self.init_noise}")
        if self.push_on not in PUSH_DOF:
            raise TreegenError(f"--push-on must be one of {sorted(PUSH_DOF)}, got {self.push_on!r}")
        if self.push_time is not None:
            end = self.steps * plant.CONTROL_PERIOD
            if not (math.isfinite(self.push_time) and 0 <= self.push_time < end):
                raise TreegenError(f"--push-time {self.push_time} s is outside the episode [0, {end:g}) s")
            if not math.isfinite(self.push_force):
                raise TreegenError(f"--push-force must be finite, got {self.push_force}")
            if not (math.isfinite(self.push_duration) and self.push_duration > 0):
                raise TreegenError(f"--push-duration must be > 0, got {self.push_duration}")
        n = len(plant.OBS_NAMES)
        if len(self.sensor_noise) not in (1, n):
            raise TreegenError(f"--sensor-noise takes 1 or {n} values {list(plant.OBS_NAMES)}, "
                               f"got {len(self.sensor_noise)}")
        if not all(math.isfinite(s) and s >= 0 for s in self.sensor_noise):
            raise TreegenError(f"--sensor-noise values must be finite and >= 0, got {list(self.sensor_noise)}")

    @property
    def push_steps(self) -> range:
        """The control steps during which the push acts (empty without a push)."""
        if self.push_time is None:
            return range(0)
        first = int(round(self.push_time / plant.CONTROL_PERIOD))
        return range(first, first + max(1, int(round(self.push_duration / plant.CONTROL_PERIOD))))

    @property
    def push_qfrc(self) -> np.ndarray:
        qfrc = np.zeros(len(PUSH_DOF))
        qfrc[PUSH_DOF[self.push_on]] = self.push_force
        return qfrc

    def sensor_sigma(self) -> np.ndarray:
        return np.broadcast_to(np.asarray(self.sensor_noise, dtype=np.float64), (len(plant.OBS_NAMES),)).copy()

    def noise(self, seed: int) -> np.ndarray | None:
        """The sensor noise of one episode, drawn up front from its seed, so every policy sees the same."""
        sigma = self.sensor_sigma()
        if not sigma.any():
            return None
        rng = np.random.default_rng([seed, SENSOR_NOISE_STREAM])
        return rng.standard_normal((self.steps, len(sigma))) * sigma

    def to_dict(self) -> dict:
        d = asdict(self)
        d["sensor_noise"] = self.sensor_sigma().tolist()
        d["push_steps"] = [self.push_steps.start, self.push_steps.stop] if self.push_time is not None else None
        d["push_impulse"] = self.push_force * len(self.push_steps) * plant.CONTROL_PERIOD
        d["control_period"] = plant.CONTROL_PERIOD
        return d


# --- the closed loop -------------------------------------------------------------------------------
@dataclass
class Episode:
    """One episode of one policy; arrays are NaN after the episode ends."""

    seed: int
    obs: np.ndarray  # (steps+1, 4) the plant's states
    seen: np.ndarray  # (steps, 4) what the controller was given (state + sensor noise)
    act: np.ndarray  # (steps,) the controller's outputs
    reward: float
    length: int


class Loop:
    """One MuJoCo pendulum reused episode after episode; runs any policy obs -> force under a scenario."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.batch = plant.PlantBatch(1, init_noise=scenario.init_noise)  # its reset is the one evaluate uses
        self.env = self.batch.envs[0]

    def run(self, act, index: int) -> Episode:
        """Episode `index` (seed scenario.seed + index) with act(obs: (4,) float64) -> float."""
        sc, env, batch = self.scenario, self.env, self.batch
        seed = sc.seed + index
        n, steps = len(plant.OBS_NAMES), sc.steps
        obs_rec = np.full((steps + 1, n), np.nan)
        seen_rec = np.full((steps, n), np.nan)
        act_rec = np.full(steps, np.nan)
        obs = batch.reset([seed])[0]
        obs_rec[0] = obs
        noise = sc.noise(seed)
        push, qfrc = sc.push_steps, sc.push_qfrc
        low, high = plant.ACTION_LOW, plant.ACTION_HIGH
        u_buf = np.zeros(1)
        reward, length = 0.0, 0
        for t in range(steps):
            seen = obs if noise is None else obs + noise[t]
            u = act(seen)
            seen_rec[t] = seen
            act_rec[t] = u
            u_buf[0] = min(max(u, low), high)  # PlantBatch's clip; NaN stays NaN as with np.clip
            pushing = t in push
            if pushing:
                batch.apply_push(0, qfrc)
            obs, r, terminated, _, _ = env.step(u_buf)
            if pushing:
                batch.clear_push(0)
            reward += r
            length += 1
            obs_rec[t + 1] = obs
            if terminated:
                break
        return Episode(seed, obs_rec, seen_rec, act_rec, float(reward), length)


def tree_policy(tree: tree_mod.Tree):
    """The tree's action for one plant observation (reordered to the tree's inputs), via Tree.predict."""
    idx = input_indices(tree.inputs, "the tree")
    if idx == list(range(len(plant.OBS_NAMES))):
        return lambda obs: float(tree.predict(obs[None, :])[0])
    return lambda obs: float(tree.predict(obs[None, idx])[0])


def input_indices(names, what: str) -> list[int]:
    """Where each named input sits in the plant's observation."""
    missing = [n for n in names if n not in plant.OBS_NAMES]
    if missing:
        raise TreegenError(f"{what} reads inputs {missing} that the plant does not observe "
                           f"(it observes {list(plant.OBS_NAMES)})")
    return [plant.OBS_NAMES.index(n) for n in names]


# --- the FMU as a controller ----------------------------------------------------------------------
_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")


def read_fmu(path) -> tuple:
    """The checked model description of an FMI 2.0 Co-Simulation FMU and its member names; FmuError if unusable."""
    import fmpy
    from fmpy.model_description import ValidationError

    p = Path(path)

    def fail(msg: str):
        raise FmuError(f"FMU {p}: {msg}")

    if not p.exists():
        fail("no such file")
    if p.is_dir():
        fail("is a directory, not an .fmu file")
    if not zipfile.is_zipfile(p):
        fail("not a zip archive (an FMU is a zip file holding modelDescription.xml and binaries/)")
    try:
        with zipfile.ZipFile(p) as zf:
            names = set(zf.namelist())
            bad = zf.testzip()
    except (zipfile.BadZipFile, OSError, EOFError) as e:
        fail(f"unreadable zip archive ({_first_line(e)})")
    if bad is not None:
        fail(f"zip member {bad} is corrupt (CRC mismatch)")
    if "modelDescription.xml" not in names:
        fail("no modelDescription.xml in the archive")
    try:
        md = fmpy.read_model_description(str(p), validate=True)
    except ValidationError as e:
        fail(f"modelDescription.xml fails the FMI schema: {e.problems[0] if e.problems else e}")
    except Exception as e:  # lxml's syntax errors and fmpy's own complaints
        fail(f"modelDescription.xml cannot be read ({type(e).__name__}: {_first_line(e)})")
    if md.fmiVersion != "2.0":
        fail(f"fmiVersion {md.fmiVersion!r}: only FMI 2.0 Co-Simulation FMUs are supported")
    if md.coSimulation is None:
        fail("no CoSimulation interface in modelDescription.xml (Model Exchange only)")
    return md, names


def described_tree_sha256(md) -> str | None:
    """The sha256 of the tree file a treegen FMU says (in its description) it was exported from."""
    said = re.search(r"sha256 ([0-9a-f]{64})", md.description or "")
    return said.group(1) if said else None


def find_source_tree(fmu_path) -> Path:
    """The tree file a treegen FMU was exported from, found beside it or as the checkout's generated/tree.json.

    Only a file whose sha256 is the one the FMU names is taken; anything else is an error asking for --tree.
    """
    fmu_path = Path(fmu_path)
    md, _ = read_fmu(fmu_path)
    sha = described_tree_sha256(md)
    if sha is None:
        raise TreegenError(f"FMU {fmu_path} does not name the tree it was exported from: give it with --tree")
    here = fmu_path.resolve().parent
    candidates = [here / "tree.json", here.parent / "tree.json",
                  Path(__file__).resolve().parent.parent / "generated" / "tree.json"]
    for c in dict.fromkeys(candidates):
        if c.is_file():
            try:
                if tree_mod.load(c).sha256 == sha:
                    return c
            except tree_mod.TreeFileError:
                continue
    raise TreegenError(f"FMU {fmu_path} was exported from the tree with sha256 {sha[:12]}..., which is not at "
                       f"{', '.join(str(c) for c in dict.fromkeys(candidates))}: give it with --tree")


class FmuController:
    """An FMI 2.0 Co-Simulation FMU opened once, with its hot calls pre-bound: act(obs) -> force.

    fmpy loads, checks and instantiates it; the per-step fmi2SetReal/fmi2DoStep/fmi2GetReal go straight to the
    shared library through function pointers bound once, with value references and buffers allocated once and
    no call logger (fmpy's formats every argument of every call).
    """

    def __init__(self, path, inputs, output: str, step_size: float = plant.CONTROL_PERIOD):
        self.path = Path(path)
        self.step_size = float(step_size)
        self.log: list[str] = []
        self.fmu = None
        self._tmp = None
        self._instantiated = False
        self._open_flag = [False]  # shared with the bound act(), which must refuse to run once closed
        try:
            self._open(list(inputs), output)
        except BaseException:
            self.close()
            raise

    def _fail(self, msg: str):
        raise FmuError(f"FMU {self.path}: {msg}")

    def _open(self, inputs: list[str], output: str) -> None:
        import fmpy

        md, names = read_fmu(self.path)
        p = self.path
        self.model_description = md
        self.guid = md.guid
        mid = md.coSimulation.modelIdentifier
        binary = f"binaries/{fmpy.platform}/{mid}{fmpy.sharedLibraryExtension}"
        if binary not in names:
            have = sorted(n for n in names if n.startswith("binaries/") and not n.endswith("/"))
            self._fail(f"no binary for this platform: {binary} is missing (the archive has "
                       f"{have if have else 'no binaries at all'})")

        variables = {v.name: v for v in md.modelVariables}
        out = variables.get(output)
        if out is None or out.causality != "output" or out.type != "Real":
            self._fail(f"no Real output named {output!r} (outputs: "
                       f"{[v.name for v in md.modelVariables if v.causality == 'output']})")
        fmu_inputs = [v for v in md.modelVariables if v.causality == "input"]
        if sorted(v.name for v in fmu_inputs) != sorted(inputs):
            self._fail(f"inputs {[v.name for v in fmu_inputs]} are not the tree's inputs {inputs}")
        not_real = [v.name for v in fmu_inputs if v.type != "Real"]
        if not_real:
            self._fail(f"inputs {not_real} are not Real")
        self.input_names = list(inputs)
        self.output_name = output

        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
        from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE

        self._tmp = tempfile.mkdtemp(prefix="treegen-fmu-")
        try:
            fmpy.extract(str(p), self._tmp)
        except Exception as e:
            self._fail(f"cannot extract ({_first_line(e)})")
        try:
            # fmiCallLogger=None: fmpy's call logger formats every argument and costs ~4x the call itself
            self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._tmp, modelIdentifier=mid,
                                 instanceName="treegen_cosim", fmiCallLogger=None)
        except AttributeError as e:  # a required fmi2 function is not exported
            self._fail(f"the binary {binary} lacks an FMI 2.0 function ({_first_line(e)})")
        except Exception as e:
            self._fail(f"the binary {binary} cannot be loaded ({_first_line(e)})")

        self._logger = fmi2CallbackLoggerTYPE(self._on_log)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = self._logger
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
        try:
            from fmpy.logging import addLoggerProxy  # formats the FMU's printf-style messages in C

            addLoggerProxy(ctypes.byref(self._callbacks))
        except Exception:  # without the proxy the message arrives unformatted, which is still readable
            pass
        try:
            self.fmu.instantiate(callbacks=self._callbacks, loggingOn=False)
        except Exception:
            said = f"; the FMU logged: {' | '.join(self.log[-3:])}" if self.log else ""
            self._fail(f"fmi2Instantiate refused it (guid {md.guid} in modelDescription.xml; a guid that does "
                       f"not match the binary's is the usual cause){said}")
        self._instantiated = True

        self.input_vrs = [variables[n].valueReference for n in inputs]
        self.output_vr = out.valueReference
        self._idx = input_indices(inputs, f"FMU {self.path}")
        self._steps_done = [0]  # shared with the bound act(): the step count, so doStep gets t = k * h
        self._started = False
        self.act = self._bind_act()
        self._open_flag[0] = True

    def _bind_act(self):
        """act(obs) -> force with everything resolved once: its own function pointers (restype int, no argtypes,
        so ctypes converts nothing), ctypes arguments made once, the input buffer shared with numpy."""
        lib = ctypes.CDLL(self.fmu.dll._name, handle=self.fmu.dll._handle)  # fresh pointers: fmpy's keep argtypes
        set_real, do_step, get_real = lib.fmi2SetReal, lib.fmi2DoStep, lib.fmi2GetReal
        for fn in (set_real, do_step, get_real):
            fn.restype, fn.argtypes = ctypes.c_int, None  # every argument below is already a ctypes object
        c = ctypes.c_void_p(self.fmu.component)
        n_in, n_out = ctypes.c_size_t(len(self.input_vrs)), ctypes.c_size_t(1)
        vr_in = (ctypes.c_uint * len(self.input_vrs))(*self.input_vrs)
        vr_out = (ctypes.c_uint * 1)(self.output_vr)
        buf = np.zeros(len(self.input_vrs))
        buf_ptr = buf.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
        out = (ctypes.c_double * 1)()
        t, h, no_set_state_before = ctypes.c_double(0.0), ctypes.c_double(self.step_size), ctypes.c_int(1)
        step = self.step_size
        idx = None if self._idx == list(range(len(plant.OBS_NAMES))) else np.array(self._idx)
        steps_done, is_open, fail, path = self._steps_done, self._open_flag, self._status_failure, self.path

        def act(obs) -> float:
            """Set the inputs, advance one control period, read the output."""
            if not is_open[0]:  # the library is unloaded after close(): calling it would crash the process
                raise FmuError(f"FMU {path}: act() after close()")
            buf[:] = obs if idx is None else obs[idx]
            k = steps_done[0]
            t.value = k * step
            s1 = set_real(c, vr_in, n_in, buf_ptr)
            s2 = do_step(c, t, h, no_set_state_before)
            s3 = get_real(c, vr_out, n_out, out)
            if s1 > 1 or s2 > 1 or s3 > 1:
                fail(s1, s2, s3)
            steps_done[0] = k + 1
            return out[0]

        return act

    def _on_log(self, env, instance, status, category, message) -> None:
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        text = message.decode("utf-8", "replace") if message else ""
        if len(self.log) < 100:  # a chatty FMU must not grow memory without bound
            self.log.append(f"[{label}] {text}")

    def _call(self, what: str, fn, *args) -> None:
        try:
            fn(*args)
        except Exception as e:
            said = f"; the FMU logged: {' | '.join(self.log[-3:])}" if self.log else ""
            self._fail(f"{what} failed ({_first_line(e)}){said}")

    def reset(self) -> None:
        """Back to a fresh start at t = 0 (fmi2Reset after the first episode), ready for doStep."""
        fmu = self.fmu
        if self._started:
            self._call("fmi2Reset", fmu.reset)
        self._call("fmi2SetupExperiment", fmu.setupExperiment, None, 0.0)
        self._call("fmi2EnterInitializationMode", fmu.enterInitializationMode)
        self._call("fmi2ExitInitializationMode", fmu.exitInitializationMode)
        self._started = True
        self._steps_done[0] = 0

    def _status_failure(self, *statuses) -> None:
        names = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")
        bad = ", ".join(f"{n} returned {_STATUS[s] if 0 <= s < len(_STATUS) else s}"
                        for n, s in zip(names, statuses) if s > 1)
        said = f"; the FMU logged: {' | '.join(self.log[-3:])}" if self.log else ""
        self._fail(f"at t = {self._steps_done[0] * self.step_size:g} s {bad}{said}")

    def close(self) -> None:
        """Terminate and free the instance, unload the library and delete the extracted files."""
        fmu, self.fmu = self.fmu, None
        self._open_flag[0] = False
        if fmu is not None:
            try:
                if self._instantiated:
                    if self._started:
                        fmu.terminate()
                    fmu.freeInstance()  # also unloads the library
                else:
                    fmu.freeLibrary()
            except Exception:  # a failing terminate must not hide the error that brought us here
                pass
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


# --- comparing the FMU with the tree --------------------------------------------------------------
def action_differences(tree: tree_mod.Tree, ep: Episode) -> np.ndarray:
    """|u_fmu - u_tree| at every step of an FMU episode, the tree evaluated on the very states the FMU saw."""
    n = ep.length
    idx = input_indices(tree.inputs, "the tree")
    u_tree = tree.predict(ep.seen[:n][:, idx])
    u_fmu = ep.act[:n]
    with np.errstate(invalid="ignore"):
        d = np.abs(u_fmu - u_tree)
    both_nan = np.isnan(u_fmu) & np.isnan(u_tree)
    return np.where(both_nan, 0.0, np.where(np.isnan(d), np.inf, d))


def first_trajectory_difference(a: Episode, b: Episode) -> int | None:
    """The first step at which two episodes differ in state, controller input or action (None if identical)."""
    n = max(a.length, b.length)
    for t in range(n + 1):
        if not np.array_equal(a.obs[t], b.obs[t], equal_nan=True):
            return t
        if t < n and not (np.array_equal(a.seen[t], b.seen[t], equal_nan=True)
                          and np.array_equal(a.act[t : t + 1], b.act[t : t + 1], equal_nan=True)):
            return t
    return None if a.reward == b.reward else n


def identical(a: Episode, b: Episode) -> bool:
    return first_trajectory_difference(a, b) is None


# --- metrics --------------------------------------------------------------------------------------
def episode_metrics(ep: Episode, steps: int) -> dict:
    """One episode's success, return, excursions and chattering."""
    visited = ep.obs[: ep.length + 1]
    u = ep.act[: ep.length]
    return {
        "success": bool(ep.length >= steps),
        "return": ep.reward,
        "length": ep.length,
        "max_abs_theta": _finite(np.max(np.abs(visited[:, 1]))),
        "max_abs_x": _finite(np.max(np.abs(visited[:, 0]))),
        "sign_switches_per_s": sign_switches_per_s(u),
        "sign_switches_per_s_deadband": sign_switches_per_s(u, deadband=DEADBAND),
    }


def summary_metrics(episodes: list[Episode], steps: int) -> dict:
    """The metrics `treegen evaluate` reports, over these episodes."""
    traj = Trajectories(np.stack([e.obs for e in episodes]), np.stack([e.act for e in episodes]),
                        np.array([e.reward for e in episodes]), np.array([e.length for e in episodes]))
    return {k: (_finite(v) if isinstance(v, float) else v) for k, v in closed_loop_metrics(traj, steps).items()}


def _finite(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None  # JSON has no NaN; a blown-up simulation reads as null


# --- the run --------------------------------------------------------------------------------------
def cosimulate(fmu_path, tree_path, scenario: Scenario, teacher=None, teacher_dir=None,
               progress: bool = False, policies=None) -> dict:
    """Run the FMU, the tree (and the teacher) on the scenario's episodes; the result dict of the report.

    teacher: a loaded teacher (.act, .digest) for a comparison row; the caller loads it, so torch stays out of here.
    """
    tree = tree_mod.load(tree_path)
    input_indices(tree.inputs, f"tree {tree_path}")
    loop = Loop(scenario)
    teacher_act, teacher_info = None, None
    if teacher is not None and teacher is not False:
        t = teacher
        teacher_act = lambda obs: float(t.act(obs[None, :])[0])  # noqa: E731
        teacher_info = {"dir": "shipped" if teacher_dir is None else str(teacher_dir), "sha256": t.digest}
    tree_act = tree_policy(tree)
    rows, runs = [], {"fmu": [], "tree": [], "teacher": []}
    first_diff = None
    max_diff = 0.0
    total_steps = 0
    with FmuController(fmu_path, tree.inputs, tree.action_name) as fmu:
        fmu_info = {"path": str(fmu_path), "sha256": _sha256(fmu_path), "guid": fmu.guid,
                    "model_identifier": fmu.model_description.coSimulation.modelIdentifier,
                    "generation_tool": fmu.model_description.generationTool,
                    "description": fmu.model_description.description,
                    "source_tree_sha256": described_tree_sha256(fmu.model_description)}
        for i in _progress(range(scenario.episodes), progress):
            fmu.reset()
            ep_fmu = loop.run(fmu.act, i)
            ep_tree = loop.run(tree_act, i)
            # the per-step check: the tree on the very states the FMU saw at each step, in one vectorised
            # Tree.predict after the episode, so Tree.predict's per-call cost stays out of the FMU loop
            diffs = action_differences(tree, ep_fmu)
            ep_max = float(diffs.max()) if len(diffs) else 0.0
            same = identical(ep_fmu, ep_tree)
            if first_diff is None and (ep_max != 0.0 or not same):
                first_diff = _describe_difference(i, ep_fmu, ep_tree, diffs, tree)
            max_diff = max(max_diff, ep_max)
            total_steps += ep_fmu.length
            row = {"episode": i, "seed": ep_fmu.seed, "fmu": episode_metrics(ep_fmu, scenario.steps),
                   "tree": episode_metrics(ep_tree, scenario.steps), "max_action_diff": _json_float(ep_max),
                   "identical_trajectories": same}
            runs["fmu"].append(ep_fmu)
            runs["tree"].append(ep_tree)
            if teacher_act is not None:
                ep_teacher = loop.run(teacher_act, i)
                runs["teacher"].append(ep_teacher)
                row["teacher"] = episode_metrics(ep_teacher, scenario.steps)
            rows.append(row)
    summary = {k: summary_metrics(v, scenario.steps) for k, v in runs.items() if v}
    notes = []
    said = fmu_info["source_tree_sha256"]
    if said is not None and said != tree.sha256:  # a treegen FMU names its source tree; say so when it is another
        notes.append(f"the FMU says it was exported from the tree with sha256 {said}, but {tree_path} "
                     f"has sha256 {tree.sha256}")
    all_same = all(r["identical_trajectories"] for r in rows)
    result = {
        "fmu": fmu_info,
        "tree_file": str(tree_path),
        "tree_sha256": tree.sha256,
        "teacher": teacher_info,
        "scenario": scenario.to_dict(),
        "summary": summary,
        "notes": notes,
        "match": {"ok": max_diff == 0.0 and all_same, "max_action_diff": _json_float(max_diff),
                  "identical_trajectories": all_same, "fmu_steps_checked": total_steps,
                  "first_difference": first_diff},
        "episodes": rows,
    }
    if policies is not None:  # for tests and benchmarks that want the raw episodes
        policies.update(runs)
    return result


def _describe_difference(i: int, ep_fmu: Episode, ep_tree: Episode, diffs: np.ndarray, tree) -> dict:
    """Where the FMU first left the tree: an action on a state it saw, or else the trajectories."""
    nz = np.flatnonzero(diffs != 0.0)
    if len(nz):
        t = int(nz[0])
        state = ep_fmu.seen[t]
        idx = input_indices(tree.inputs, "the tree")
        return {"episode": i, "seed": ep_fmu.seed, "step": t, "kind": "action",
                "state": dict(zip(plant.OBS_NAMES, map(_json_float, state))),
                "fmu": _json_float(ep_fmu.act[t]), "tree": _json_float(tree.predict(state[None, idx])[0])}
    t = first_trajectory_difference(ep_fmu, ep_tree)
    return {"episode": i, "seed": ep_fmu.seed, "step": t, "kind": "trajectory",
            "state": dict(zip(plant.OBS_NAMES, map(_json_float, ep_fmu.obs[t]))),
            "tree_state": dict(zip(plant.OBS_NAMES, map(_json_float, ep_tree.obs[t]))),
            "fmu": _json_float(ep_fmu.act[t]) if t < len(ep_fmu.act) else None,
            "tree": _json_float(ep_tree.act[t]) if t < len(ep_tree.act) else None}


def _json_float(v) -> float | str | None:
    v = float(v)
    if math.isnan(v):
        return None
    return v if math.isfinite(v) else ("inf" if v > 0 else "-inf")


def _sha256(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _progress(it, enabled: bool):
    from tqdm import tqdm

    return tqdm(it, desc="cosim episodes", unit="ep", file=sys.stderr, disable=None if enabled else True,
                leave=False)


# --- printing -------------------------------------------------------------------------------------
def format_table(result: dict) -> str:
    """The summary as a plain-text table (one row per policy) and the FMU-versus-tree verdict."""
    sc = result["scenario"]
    head = ["policy"] + list(METRICS)
    lines = [head] + [[name] + [format_cell(m.get(c)) for c in METRICS] for name, m in result["summary"].items()]
    widths = [max(len(row[i]) for row in lines) for i in range(len(head))]
    last_seed = sc["seed"] + sc["episodes"] - 1
    out = [f"FMU {result['fmu']['path']} against tree {result['tree_file']} (sha256 {result['tree_sha256'][:12]}...): "
           f"{sc['episodes']} episodes of up to {sc['steps']} steps, seeds {sc['seed']}..{last_seed}"]
    out += ["  ".join([row[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(row[1:], widths[1:])]) for row in lines]
    match = result["match"]
    n_ep = len(result["episodes"])
    out.append(f"FMU vs tree: {n_ep} episodes, {match['fmu_steps_checked']} FMU steps checked: "
               f"max |force_fmu - force_tree| = {format_cell(match['max_action_diff'])}, trajectories "
               f"{'identical' if match['identical_trajectories'] else 'DIFFER'}")
    out += [f"note: {n}" for n in result["notes"]]
    d = match["first_difference"]
    if d is not None:
        state = ", ".join(f"{k}={v!r}" for k, v in d["state"].items())
        out.append(f"MISMATCH: first difference in episode {d['episode']} (seed {d['seed']}) at step {d['step']} "
                   f"({d['kind']}): state [{state}], FMU force {d['fmu']!r}, tree force {d['tree']!r}")
    return "\n".join(out)
