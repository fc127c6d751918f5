"""Certify specs for an analytic plant (a top-level `plant = "..."`): reach-avoid and invariant certificates over
the plant's own state, read and checked before any work starts (docs/CERTIFICATES.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from treegen.certify.spec import _int as _spec_int
from treegen.certify.spec import _num
from treegen.errors import TreegenError

KINDS = ("reach-avoid", "invariant")
EXPECT = ("certified", "refuted", "unknown", "any")
MAX_HORIZON = 10_000  # steps: beyond this one certificate's interval propagation outgrows any sensible budget
_TOP = {"description", "seed", "plant", "falsification", "certificate"}
_FALSIFY = {"evaluations", "samples"}
_COMMON = {"name", "kind", "description", "budget", "falsify", "expect"}
DEFAULT_BUDGET = 200_000  # box-steps (reach-avoid) or cells (invariant): work, so a result never depends on load
_KEYS = {"reach-avoid": _COMMON | {"start", "goal", "safe", "horizon", "into", "max_depth", "max_boxes", "max_splits",
                                   "max_width", "min_proved", "initial_splits", "sets", "generators", "expect_proved",
                                   "reuse", "reuse_region", "cell_widths", "max_cells", "cell_fixpoint"},
         "invariant": _COMMON | {"center", "q", "r", "limits", "contains", "grid", "max_depth", "max_splits",
                                 "scales", "copies", "shrink_to", "shrink_steps", "shape", "margin", "sigma", "radii",
                                 "divisions"}}
SHAPES = ("ellipsoid", "sliding")
_ELLIPSOID_ONLY = ("center", "q", "r", "contains", "grid", "scales", "copies", "shrink_to", "shrink_steps")
_SLIDING_ONLY = ("margin", "sigma", "radii", "divisions")


@dataclass
class PlantCertificate:
    name: str
    kind: str
    description: str = ""
    budget: int = DEFAULT_BUDGET  # box-steps propagated (reach-avoid) or cells checked (invariant)
    falsify: bool = True
    expect: str = "certified"
    start: tuple | None = None  # (lo, hi) over the state
    goal: tuple | None = None
    safe: tuple | None = None
    horizon: int = 100
    into: str | None = None
    max_depth: int = 12
    max_boxes: int = 64
    max_splits: int = 3
    max_width: float = 0.25
    min_proved: float = 1.0  # the volume fraction that counts as certified
    expect_proved: float | None = None  # the exact proved fraction CI holds the result to (budgets count work)
    initial_splits: int = 0  # bisect the start set this many times before the first propagation
    sets: str = "boxes"  # reach-avoid: "boxes" (interval) or "zonotopes" (centred-form steps, plant_zonotope.py)
    generators: int = 8  # zonotopes: generators kept per set
    reuse: bool = False  # zonotopes: a set inside start boxes proved already is done (certify/proof_memo.py)
    reuse_region: tuple | None = None  # with reuse: boxes beyond the start set, in this box, proved for reuse too
    cell_widths: tuple = ()  # cells: the grid's widths in the switching coordinates (powers of two)
    max_cells: int = 1_000_000  # cells: the most cells one step (or the fixpoint) may hold
    cell_fixpoint: bool = False  # cells: iterate to an invariant set of cells (all time) instead of `horizon` steps
    center: np.ndarray | None = None
    q: tuple = ()
    r: float = 1.0
    limits: tuple | None = None
    contains: tuple | None = None
    grid: int = 8
    scales: int = 12
    copies: tuple = (0,)
    shrink_to: tuple | None = None  # invariant: a smaller box (the goal) every trajectory is driven into
    shrink_steps: int = 0
    shape: str = "ellipsoid"  # invariant: a Riccati ellipsoid, or a sliding set (certify/sliding_set.py)
    margin: float = 1.02  # sliding: the designed set's factor on every forcing term of its one-step bound
    sigma: float | None = None  # sliding: the slab's half-width |s| <= sigma (None: designed)
    radii: tuple | None = None  # sliding: the box's half-widths in the sliding coordinates (None: designed)
    divisions: tuple = (8, 4, 4, 4)  # sliding: the first grid over the set, per coordinate


@dataclass
class PlantSpec:
    path: Path
    plant: object
    description: str = ""
    seed: int = 0
    falsify_evaluations: int = 200
    falsify_samples: int = 200
    certificates: list[PlantCertificate] = field(default_factory=list)


def is_plant_spec(data: dict) -> bool:
    return isinstance(data, dict) and "plant" in data


def parse(path: Path, data: dict, plant_override=None) -> PlantSpec:
    """Check every field; a mistake is a TreegenError naming the file and the field."""
    from treegen import plants

    def fail(where, msg):
        raise TreegenError(f"{path}: {where}: {msg}")

    extra = sorted(set(data) - _TOP)
    if extra:
        fail("top level", f"unknown key {extra[0]!r} (allowed: {', '.join(sorted(_TOP))})")
    pid = plant_override or data.get("plant")
    if not isinstance(pid, str):
        fail("plant", "expected a plant id string")
    plant = plants.get(pid)
    dyn = plant.dynamics
    if dyn is None:
        with_equations = ", ".join(p.id for p in plants.registered() if p.dynamics is not None)
        fail("plant", f"{plant.id} has no analytic dynamics for a reach-avoid or invariant certificate (those with "
                      f"equations: {with_equations}; the MuJoCo cart-pole uses the spec format of "
                      f"verify/certify-default.toml)")
    spec = PlantSpec(path=path, plant=plant, description=_get(data, "description", str, "", "top level", fail),
                     seed=_int(data, "seed", 0, 0, 2**32 - 1, "top level", fail))
    fal = data.get("falsification", {})
    if not isinstance(fal, dict):
        fail("falsification", "expected a table")
    bad = sorted(set(fal) - _FALSIFY)
    if bad:
        fail("[falsification]", f"unknown key {bad[0]!r} (allowed: {', '.join(sorted(_FALSIFY))})")
    spec.falsify_evaluations = _int(fal, "evaluations", 200, 0, 10**6, "[falsification]", fail)
    spec.falsify_samples = _int(fal, "samples", 200, 0, 10**6, "[falsification]", fail)
    raw = data.get("certificate", [])
    if not isinstance(raw, list) or not raw:
        fail("certificate", "needs at least one [[certificate]] table")
    names = set()
    for k, c in enumerate(raw):
        if not isinstance(c, dict):
            fail(f"certificate[{k}]", "expected a table")
        name = _get(c, "name", str, None, f"certificate[{k}]", fail)
        if name in names:
            fail(f"certificate[{k}]", f"duplicate name {name!r}")
        names.add(name)
        where = f"certificate {name!r}"
        kind = _get(c, "kind", str, None, where, fail)
        if kind not in KINDS:
            fail(f"{where}: kind", f"{kind!r} is not one of {', '.join(KINDS)}")
        bad = sorted(set(c) - _KEYS[kind])
        if "seconds" in bad:
            fail(f"{where}: seconds", "budgets count work, not time (a result must not depend on the machine's "
                                      "load): give 'budget', box-steps for reach-avoid, cells for invariant")
        if bad:
            fail(where, f"unknown key {bad[0]!r} (allowed: {', '.join(sorted(_KEYS[kind]))})")
        cert = PlantCertificate(name=name, kind=kind, description=_get(c, "description", str, "", where, fail),
                                budget=_int(c, "budget", DEFAULT_BUDGET, 1, 10**9, where, fail))
        cert.falsify = _get(c, "falsify", bool, True, where, fail)
        cert.expect = _get(c, "expect", str, "certified", where, fail)
        if cert.expect not in EXPECT:
            fail(f"{where}: expect", f"{cert.expect!r} is not one of {', '.join(EXPECT)}")
        cert.max_depth = _int(c, "max_depth", 12, 0, 40, where, fail)
        cert.max_splits = _int(c, "max_splits", 3, 0, 20, where, fail)
        if kind == "reach-avoid":
            cert.start = _box(c, "start", dyn, where, fail, allow_empty=True, in_range=True)
            cert.safe = _box(c, "safe", dyn, where, fail, default=(dyn.state_low, dyn.state_high))
            cert.goal = _box(c, "goal", dyn, where, fail) if "goal" in c else None
            if cert.goal is not None and not np.all((cert.goal[0] <= cert.safe[1]) & (cert.safe[0] <= cert.goal[1])):
                fail(f"{where}: goal", "the goal set does not meet the safe set: it is empty inside it")
            cert.horizon = _int(c, "horizon", None, 1, MAX_HORIZON, where, fail)
            if cert.horizon > cert.budget:
                fail(f"{where}: horizon", f"{cert.horizon} steps is too long for the budget of {cert.budget} "
                                          f"box-steps (one start box alone may need {cert.horizon})")
            cert.max_boxes = _int(c, "max_boxes", 64, 1, 10**5, where, fail)
            cert.max_width = _num(c, "max_width", 0.25, 1e-6, 1.0, where, fail)
            cert.min_proved = _num(c, "min_proved", 1.0, 0.0, 1.0, where, fail)
            if "expect_proved" in c:
                cert.expect_proved = _num(c, "expect_proved", None, 0.0, 1.0, where, fail)
            cert.initial_splits = _int(c, "initial_splits", 0, 0, 20, where, fail)
            cert.sets = _get(c, "sets", str, "boxes", where, fail)
            if cert.sets not in ("boxes", "zonotopes", "cells"):
                fail(f"{where}: sets", f"{cert.sets!r} is not one of boxes, zonotopes, cells")
            if cert.sets == "cells":
                widths = c.get("cell_widths")
                if not _numbers(widths, dyn.dim) or not all(v > 0 and math.frexp(v)[0] == 0.5 for v in widths):
                    fail(f"{where}: cell_widths", f"expected {dyn.dim} powers of two (the grid's widths in the "
                                                  "switching coordinates, so every cell bound is exact)")
                cert.cell_widths = tuple(float(v) for v in widths)
                if "goal" in c or "into" in c:
                    fail(f"{where}: sets", "cells prove safety only: drop 'goal' and 'into'")
                cert.max_cells = _int(c, "max_cells", 1_000_000, 1, 10**8, where, fail)
                cert.cell_fixpoint = _get(c, "cell_fixpoint", bool, False, where, fail)
            elif any(k in c for k in ("cell_widths", "max_cells", "cell_fixpoint")):
                fail(f"{where}: sets", "cell_widths, max_cells and cell_fixpoint need sets = \"cells\"")
            cert.generators = _int(c, "generators", 8, 2, 64, where, fail)
            cert.reuse = _get(c, "reuse", bool, False, where, fail)
            if cert.reuse and (cert.sets != "zonotopes" or cert.goal is None):
                fail(f"{where}: reuse", "proof reuse needs sets = \"zonotopes\" and a goal")
            if "reuse_region" in c:
                if not cert.reuse:
                    fail(f"{where}: reuse_region", "a reuse region needs reuse = true")
                cert.reuse_region = _box(c, "reuse_region", dyn, where, fail)
                if not np.all((cert.reuse_region[0] <= cert.start[0]) & (cert.start[1] <= cert.reuse_region[1])):
                    fail(f"{where}: reuse_region", "the reuse region must hold the start set")
            if cert.generators < 2 * dyn.dim:
                fail(f"{where}: generators", f"{cert.generators} is below 2 x {dyn.dim} (the box joins every step)")
            if "into" in c:
                cert.into = _get(c, "into", str, None, where, fail)
                if not any(p.name == cert.into and p.kind == "invariant" for p in spec.certificates):
                    fail(f"{where}: into", f"{cert.into!r} is not an invariant certificate listed before this one")
        elif c.get("shape") == "sliding":
            _sliding(c, cert, dyn, where, fail)
        else:
            if c.get("shape", "ellipsoid") != "ellipsoid":
                fail(f"{where}: shape", f"{c['shape']!r} is not one of {', '.join(SHAPES)}")
            bad = [k for k in _SLIDING_ONLY if k in c]
            if bad:
                fail(f"{where}: {bad[0]}", 'only a sliding set reads it: add shape = "sliding"')
            d = dyn.dim
            center = c.get("center", [0.0] * d)
            if not _numbers(center, d):
                fail(f"{where}: center", f"expected {d} finite numbers ({', '.join(dyn.state_names)})")
            cert.center = np.array(center, dtype=np.float64)
            q = c.get("q", [1.0] * d)
            if not _numbers(q, d) or min(q) <= 0:
                fail(f"{where}: q", f"expected {d} positive numbers (the LQR state weights)")
            cert.q = tuple(float(v) for v in q)
            cert.r = _num(c, "r", 1.0, 1e-9, 1e9, where, fail)
            cert.limits = _box(c, "limits", dyn, where, fail, default=(dyn.state_low, dyn.state_high))
            cert.contains = _box(c, "contains", dyn, where, fail) if "contains" in c else None
            cert.grid = _int(c, "grid", 8, 1, 256, where, fail)
            cert.scales = _int(c, "scales", 12, 1, 200, where, fail)
            copies = c.get("copies", [0])
            if not isinstance(copies, list) or not copies or not all(isinstance(v, int) and not isinstance(v, bool)
                                                                      and abs(v) <= 8 for v in copies):
                fail(f"{where}: copies", "expected a list of whole periods, each in -8..8")
            if any(copies) and not any(dyn.periodic):
                fail(f"{where}: copies", f"{plant.id} has no periodic state: the only copy is 0")
            cert.copies = tuple(copies)
            cert.shrink_to = _box(c, "shrink_to", dyn, where, fail) if "shrink_to" in c else None
            cert.shrink_steps = _int(c, "shrink_steps", 0, 0, MAX_HORIZON, where, fail)
        spec.certificates.append(cert)
    return spec


def _sliding(c, cert: PlantCertificate, dyn, where, fail) -> None:
    """The keys of a sliding set: margin, or sigma and radii given outright; the first grid; the limits box."""
    bad = [k for k in _ELLIPSOID_ONLY if k in c]
    if bad:
        fail(f"{where}: {bad[0]}", "a sliding set does not read it (only an ellipsoid does)")
    d = dyn.dim
    cert.shape = "sliding"
    cert.margin = _num(c, "margin", 1.02, 1.0, 10.0, where, fail)
    if ("sigma" in c) != ("radii" in c):
        fail(f"{where}: {'radii' if 'sigma' in c else 'sigma'}", "give sigma and radii together (or neither: then "
                                                                  "the set is designed with `margin`)")
    if "sigma" in c:
        cert.sigma = _num(c, "sigma", None, 1e-12, 1e12, where, fail)
        radii = c["radii"]
        if not _numbers(radii, d - 1) or min(radii) <= 0:
            fail(f"{where}: radii", f"expected {d - 1} positive numbers (the box's half-widths in the sliding "
                                    "coordinates)")
        cert.radii = tuple(float(v) for v in radii)
    div = c.get("divisions", [8, 4, 4, 4][:d] + [4] * (d - 4))
    if not (isinstance(div, list) and len(div) == d and all(isinstance(v, int) and not isinstance(v, bool)
                                                             and 1 <= v <= 64 for v in div)):
        fail(f"{where}: divisions", f"expected {d} whole numbers in 1..64 (the first grid over the set)")
    cert.divisions = tuple(div)
    cert.limits = _box(c, "limits", dyn, where, fail, default=(dyn.state_low, dyn.state_high))


def _numbers(v, n) -> bool:
    return (isinstance(v, list) and len(v) == n and
            all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v))


def _get(obj, key, kind, default, where, fail):
    if key not in obj:
        if default is None:
            fail(where, f"missing {key!r}")
        return default
    if not isinstance(obj[key], kind):
        fail(f"{where}: {key}", f"expected {'true or false' if kind is bool else 'a string'}")
    return obj[key]


def _int(obj, key, default, lo, hi, where, fail) -> int:
    if key not in obj and default is None:
        fail(where, f"missing {key!r}")
    return _spec_int(obj, key, default, lo, hi, where, fail)


def _box(obj, key, dyn, where, fail, default=None, allow_empty=False, in_range=False) -> tuple:
    """A box over the state; a state it leaves out ranges over the plant's range (the start set needs all)."""
    if key not in obj:
        if default is None:
            fail(where, f"missing {key!r}")
        return np.array(default[0], dtype=np.float64), np.array(default[1], dtype=np.float64)
    b = obj[key]
    if not isinstance(b, dict):
        like = ", ".join(f"{n} = [lo, hi]" for n in dyn.state_names)
        fail(f"{where}: {key}", "expected a table like { " + like + " }")
    extra = sorted(set(b) - set(dyn.state_names))
    if extra:
        fail(f"{where}: {key}", f"{extra[0]!r} is not a state of the plant ({', '.join(dyn.state_names)})")
    lo, hi = np.array(dyn.state_low, dtype=np.float64), np.array(dyn.state_high, dtype=np.float64)
    for i, n in enumerate(dyn.state_names):
        if n not in b:
            if in_range:
                fail(f"{where}: {key}", f"missing {n!r}: the start set needs all of {', '.join(dyn.state_names)}")
            continue
        iv = b[n]
        if not _numbers(iv, 2):
            fail(f"{where}: {key}.{n}", "expected [lo, hi] with two finite numbers")
        if iv[0] > iv[1] and not allow_empty:
            fail(f"{where}: {key}.{n}", f"empty interval [{iv[0]}, {iv[1]}]")
        if in_range and (iv[0] < dyn.state_low[i] or iv[1] > dyn.state_high[i]):
            fail(f"{where}: {key}.{n}", f"[{iv[0]}, {iv[1]}] is outside the plant's range "
                 f"[{dyn.state_low[i]:g}, {dyn.state_high[i]:g}]")
        lo[i], hi[i] = iv
    return lo, hi
