"""The plant value: spaces, names, units, failure rule, reset box, perturbation axes, features and recipe."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from treegen.plants.dynamics import EQUATIONS, LINEARISED, MUJOCO, NONE, Certify

UNSTATED = ("none is stated for it (a plant TOML file cannot state equations or a linearisation; a module:factory "
            "plant can, as Plant.dynamics or Plant.certify)")


@dataclass(frozen=True)
class Signal:
    """One observation entry: its name (a C identifier), unit and typical range (for plots and spec sampling)."""

    name: str
    unit: str
    low: float
    high: float
    description: str = ""


@dataclass(frozen=True)
class ActionSpace:
    """A Box of len(names) outputs with per-output bounds, or a Discrete choice among labels (kind "discrete")."""

    kind: str  # "box" or "discrete"
    names: tuple[str, ...]  # box: one per output; discrete: the one action's name
    units: tuple[str, ...] = ()
    low: tuple[float, ...] = ()
    high: tuple[float, ...] = ()
    labels: tuple[str, ...] = ()  # discrete: one per action index, in index order

    def __post_init__(self):
        if self.kind == "box":
            n = len(self.names)
            if not (n and len(self.units) == n and len(self.low) == n and len(self.high) == n) or self.labels:
                raise ValueError("a box action space needs one name, unit, low and high per output, and no labels")
            if any(not (math.isfinite(a) and math.isfinite(b) and a < b) for a, b in zip(self.low, self.high)):
                raise ValueError("a box action's bounds must be finite with low < high")
        elif self.kind == "discrete":
            if len(self.names) != 1 or len(self.labels) < 2 or len(set(self.labels)) != len(self.labels):
                raise ValueError("a discrete action space has one name and at least two distinct labels")
        else:
            raise ValueError(f"action space kind {self.kind!r}: choose box or discrete")

    @property
    def is_discrete(self) -> bool:
        return self.kind == "discrete"

    @property
    def outputs(self) -> int:
        """How many numbers one action holds: the box's width, or 1 for a discrete choice."""
        return len(self.names)

    @property
    def n(self) -> int:
        """How many discrete actions; 0 for a box."""
        return len(self.labels)

    def describe(self) -> str:
        if self.is_discrete:
            return f"Discrete({self.n}) {self.names[0]}: " + ", ".join(f"{i}={lab}" for i, lab in enumerate(self.labels))
        return "Box(" + ", ".join(f"{nm} [{lo:g}, {hi:g}]{' ' + u if u else ''}"
                                  for nm, u, lo, hi in zip(self.names, self.units, self.low, self.high)) + ")"


def box_action(*outputs: tuple[str, str, float, float]) -> ActionSpace:
    """ActionSpace from (name, unit, low, high) per output."""
    names, units, low, high = zip(*outputs)
    return ActionSpace("box", tuple(names), tuple(units), tuple(map(float, low)), tuple(map(float, high)))


def discrete_action(name: str, *labels: str) -> ActionSpace:
    return ActionSpace("discrete", (name,), labels=tuple(labels))


@dataclass(frozen=True)
class Feature:
    """A physics-aware feature over named observation entries: bias + sum(c * x) + sum(c * x_a * x_b).

    Linear when `products` is empty (the tree file's version-2 features); products make it a quadratic form.
    """

    name: str
    terms: tuple[tuple[str, float], ...]
    bias: float = 0.0
    products: tuple[tuple[str, str, float], ...] = ()
    why: str = ""

    @property
    def is_linear(self) -> bool:
        return not self.products


@dataclass(frozen=True)
class PerturbationAxis:
    """One robustness axis: a velocity kick on a named joint, sensor noise, reset width, or a MuJoCo model edit.

    kind: "kick" (target: joint name; added to its velocity), "sensor_noise", "reset_width", or "model"
    (target: a body, joint or actuator name, or an actuator index for unnamed ones; field one of body_mass, actuator_gear, dof_damping; a multiplier).
    levels: the default severity ladder, mildest first.
    """

    name: str
    kind: str
    unit: str
    levels: tuple[float, ...]
    target: str = ""
    field: str = ""
    description: str = ""  # what one level does, for robustness tables (a generic text when empty)


@dataclass(frozen=True)
class Anchor:
    """A published result on the plant, quoted only as found in its source."""

    method: str
    number: str
    source: str


@dataclass(frozen=True)
class MujocoSteps:
    """How a MuJoCo plant's Gymnasium env observes, rewards and terminates, written over a batch of MjData rows.

    Each function takes `s`, a dict of (n, size) float64 arrays: "qpos", "qvel" and every MjData attribute named in
    `fields` (flattened), plus "qpos_before" (the qpos before the step) and "obs" (observe's answer) for terminated
    and reward; and `env`, the template Gymnasium env, for its parameters (reward weights, dt). reset_qvel: how
    reset_model draws qvel ("uniform" in +-scale, or "normal": standard_normal * scale); qpos is uniform in +-scale.
    terminated runs before reward on the same s (so it may leave a value there for reward). A MuJoCo plant without
    MujocoSteps (a user's env) steps through its Gymnasium env instead.
    """

    observe: Callable[[dict], np.ndarray]
    reward: Callable[[dict, np.ndarray, np.ndarray, object], np.ndarray]  # (s, action (n, k), terminated, env)
    terminated: Callable[[dict, object], np.ndarray] | None = None  # (s, env) -> bool (n,); None: never
    fields: tuple[str, ...] = ()
    reset_qvel: str = "uniform"


@dataclass(frozen=True)
class Plant:
    """A control plant as a value: what every stage needs to know about one environment."""

    id: str
    env_id: str
    engine: str  # "mujoco" (raw mujoco on the hot path) or "gymnasium"
    observation: tuple[Signal, ...]
    action: ActionSpace
    control_period: float  # s per env.step
    episode_steps: int  # Gymnasium's max_episode_steps
    reward_threshold: float | None  # the return that counts as solved
    reset_low: tuple[float, ...]  # the reset distribution's box, in observation coordinates
    reset_high: tuple[float, ...]
    failure: str  # the termination rule, as Gymnasium states it
    terminated: Callable[[np.ndarray], np.ndarray] | None = None  # obs rows -> bool; None: never terminates
    env_kwargs: tuple[tuple[str, object], ...] = ()
    perturbations: tuple[PerturbationAxis, ...] = ()
    features: tuple[Feature, ...] = ()
    plot_signals: tuple[str, ...] = ()  # which observation entries the report plots (all when empty)
    specs: tuple[tuple[str, str], ...] = ()  # (kind, shipped spec file name), e.g. ("verify", "default.toml")
    recipe: tuple[tuple[str, object], ...] = ()  # the default distillation settings (distill.DistillConfig fields)
    zoo: str = ""  # the rl-zoo3 hyperparameters this plant's teachers use, with their source
    # algo -> rl-zoo3's hyperparameters for this plant (its hyperparams/ALGO.yml entry, transcribed as plain values)
    hyperparams: dict = field(default_factory=dict, compare=False, repr=False)
    packages: tuple[str, ...] = ()  # what `pip install` brings its environment (box2d for LunarLander)
    source: str = "builtin"  # "builtin", a TOML file's path, or "module:factory"
    # --- stepping (treegen.plants.engine) ---
    mujoco: MujocoSteps | None = None  # engine "mujoco": the env's observation, reward and termination in numpy
    reset_noise: float | None = None  # the nominal reset half-width a rollout's init_noise defaults to
    reset_width_options: tuple[str, ...] = ()  # gymnasium engine: reset options taking a half-width w; one name
    # gets {name: w}, two names (low, high) get {low: -w, high: w}; empty: the reset width cannot be changed
    kick_state: tuple[tuple[str, int], ...] = ()  # gymnasium engine: kick target name -> index into env.state
    gym_observe: Callable[[object], np.ndarray] | None = None  # gymnasium engine: obs of an env after a kick
    success: str = ""  # "survive" (all steps, never terminated), "goal" (terminated = reached), "return"
    success_threshold: float | None = None  # rule "return": the return that succeeds (default reward_threshold)
    excursions: tuple[str, ...] = ()  # observation entries whose max |value| metrics report; the first also steady
    anchors: tuple[Anchor, ...] = field(default=(), compare=False)  # what the plants grid reads its row against
    dynamics: object = field(default=None, compare=False)  # plants.dynamics.Dynamics: equations for certificates
    # what a certificate rests on; None: the equations when `dynamics` is given, else none (UNSTATED)
    certify: Certify | None = field(default=None, compare=False)
    extra: tuple[tuple[str, object], ...] = field(default=(), compare=False)

    def __post_init__(self):
        if self.certify is None:
            object.__setattr__(self, "certify", Certify(EQUATIONS) if self.dynamics is not None
                               else Certify(NONE, reason=UNSTATED))
        if (self.certify.kind == EQUATIONS) != (self.dynamics is not None):
            raise ValueError(f"plant {self.id}: certify kind \"equations\" goes with `dynamics`, and only with it")
        if self.certify.kind in (MUJOCO, LINEARISED) and self.engine != "mujoco":
            raise ValueError(f"plant {self.id}: certify kind {self.certify.kind!r} needs engine \"mujoco\"")
        lin = self.certify.linearisation
        if lin is not None and len(lin.obs_matrix) != len(self.observation):
            raise ValueError(f"plant {self.id}: the linearisation's stand-in gives {len(lin.obs_matrix)} observation "
                             f"entries, not {len(self.observation)}")
        if self.success not in ("", "survive", "goal", "return"):
            raise ValueError(f"plant {self.id}: success rule {self.success!r}: choose survive, goal or return")
        names = self.obs_names
        if len(set(names)) != len(names) or any(not n.isidentifier() for n in names):
            raise ValueError(f"plant {self.id}: observation names must be distinct identifiers, got {names}")
        if len(self.reset_low) != len(names) or len(self.reset_high) != len(names):
            raise ValueError(f"plant {self.id}: the reset box needs one low and high per observation entry")
        for f in self.features:
            used = [t[0] for t in f.terms] + [p for a, b, _ in f.products for p in (a, b)]
            unknown = [u for u in used if u not in names]
            if unknown:
                raise ValueError(f"plant {self.id}: feature {f.name} names {unknown}, not observation entries")
        for what, listed in (("plot_signals", self.plot_signals), ("excursions", self.excursions)):
            unknown = [s for s in listed if s not in names]
            if unknown:
                raise ValueError(f"plant {self.id}: {what} {unknown} are not observation entries")

    # --- names ---------------------------------------------------------------------------------------------------
    @property
    def obs_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.observation)

    @property
    def obs_units(self) -> tuple[str, ...]:
        return tuple(s.unit for s in self.observation)

    @property
    def obs_dim(self) -> int:
        return len(self.observation)

    def obs_index(self, name: str) -> int:
        return self.obs_names.index(name)

    @property
    def plotted(self) -> tuple[str, ...]:
        """The observation entries a report plots: plot_signals, or all of them."""
        return self.plot_signals or self.obs_names

    def axis(self, name: str) -> PerturbationAxis:
        for a in self.perturbations:
            if a.name == name:
                return a
        raise KeyError(name)

    def nominal_level(self, axis: PerturbationAxis) -> float:
        """The level of an axis that leaves the plant as it is: 1 for model multipliers, the reset width, else 0."""
        if axis.kind == "model":
            return 1.0
        if axis.kind == "reset_width":
            if self.reset_noise is None:
                raise ValueError(f"plant {self.id}: a reset_width axis needs the plant's nominal reset_noise")
            return float(self.reset_noise)
        return 0.0

    def spec(self, kind: str) -> str | None:
        """The shipped spec file name of a kind ("verify", "certify"), or None."""
        return dict(self.specs).get(kind)

    @property
    def success_rule(self) -> str:
        """How an episode succeeds: the explicit rule, else "return" when a threshold exists, else "survive"."""
        if self.success:
            return self.success
        return "return" if self.return_to_succeed is not None else "survive"

    @property
    def return_to_succeed(self) -> float | None:
        return self.success_threshold if self.success_threshold is not None else self.reward_threshold

    @property
    def excursion_signals(self) -> tuple[str, ...]:
        return self.excursions or self.plotted

    @property
    def kwargs(self) -> dict:
        return dict(self.env_kwargs)

    def failed(self, obs) -> np.ndarray:
        """Gymnasium's termination rule over rows of observations; a non-finite row always fails."""
        obs = np.atleast_2d(np.asarray(obs, dtype=np.float64))
        bad = ~np.isfinite(obs).all(axis=1)
        if self.terminated is not None:
            with np.errstate(invalid="ignore"):
                bad |= np.asarray(self.terminated(obs), dtype=bool)
        return bad

    def make_env(self, **overrides):
        """One unwrapped Gymnasium env of this plant; a missing optional package is a TreegenError naming it."""
        from treegen.errors import TreegenError

        try:
            import gymnasium as gym

            return gym.make(self.env_id, **{**self.kwargs, **overrides}).unwrapped
        except (ImportError, ModuleNotFoundError) as exc:
            need = " ".join(self.packages) or getattr(exc, "name", None) or "its dependencies"
            raise TreegenError(f"plant {self.id}: the environment {self.env_id} cannot be made ({exc}); "
                               f"install {need}") from None
        except Exception as exc:  # gymnasium's own errors: an unknown id, a bad kwarg, a missing dependency
            if "box2d" in str(exc).lower() or "pygame" in str(exc).lower():
                raise TreegenError(f"plant {self.id}: the environment {self.env_id} cannot be made: install "
                                   f"{' '.join(self.packages) or 'box2d pygame'}") from None
            raise TreegenError(f"plant {self.id}: the environment {self.env_id} cannot be made: {exc}") from None

    def summary(self) -> str:
        """One line: id, observation width and names, action space."""
        return f"{self.id}: obs {self.obs_dim} [{', '.join(self.obs_names)}], action {self.action.describe()}"
