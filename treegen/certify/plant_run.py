"""`treegen certify TREE --spec FILE` on an analytic plant: reach-avoid and invariant certificates of a tree, each
beside CMA-ES falsification and uniform sampling in the real Gymnasium environment."""

from __future__ import annotations

import time
import warnings

import numpy as np

from treegen.certify.plant_invariant import Ellipsoid, largest_invariant, prove_at, riccati, shifted
from treegen.certify.plant_reach import Closed, SetBox, Work, check_trajectories, reach_avoid
from treegen.certify.plant_spec import PlantCertificate, PlantSpec
from treegen.certify.tree_boxes import BoxTree
from treegen.errors import TreegenError

FORMAT = "treegen.certify"
VERSION = 1
MAX_LISTED = 20_000  # unknown start boxes listed in the report: every one, for any budget a spec sets here
MAX_PROVED_LISTED = 4000  # proved start boxes listed (the report draws them); proved_boxes counts them all
RESTS_ON_PROVED = ("proved: the plant's analytic equations (treegen/plants/<plant>.py, written from Gymnasium's "
                   "source, checked bit for bit against env.step) in outward-rounded interval arithmetic; np.sin and "
                   "np.cos taken to be within 2 ulp of the exact values")


def check_tree(tree, plant) -> None:
    """The tree must read the plant's observation and give its action."""
    if tuple(tree.inputs) != plant.obs_names:
        raise TreegenError(f"the tree's inputs {list(tree.inputs)} are not {plant.id}'s observation "
                           f"{list(plant.obs_names)}")
    if plant.action.is_discrete:
        if tree.action_low < -0.5 or tree.action_high > plant.action.n - 0.5:
            raise TreegenError(f"the tree's outputs [{tree.action_low:g}, {tree.action_high:g}] are not {plant.id}'s "
                               f"action indices 0..{plant.action.n - 1}")
    elif tree.action_low < plant.action.low[0] or tree.action_high > plant.action.high[0]:
        raise TreegenError(f"the tree's action bounds [{tree.action_low:g}, {tree.action_high:g}] exceed "
                           f"{plant.id}'s [{plant.action.low[0]:g}, {plant.action.high[0]:g}]")


def _sets(plant, cert: PlantCertificate):
    per = np.array(plant.dynamics.periodic or [0.0] * plant.dynamics.dim, dtype=np.float64)
    goal = SetBox(*cert.goal, per) if cert.goal is not None else None
    return goal, SetBox(*cert.safe, per)


def _volume(lo, hi, active) -> float:
    return float(np.prod((hi - lo)[active])) if np.any(active) else 1.0


def run_plant_certify(spec: PlantSpec, tree, tree_meta: dict, emit=print) -> dict:
    plant = spec.plant
    closed = Closed(plant.dynamics, BoxTree(tree, plant.action.n))
    results, invariants = [], {}
    t0 = time.monotonic()
    for k, cert in enumerate(spec.certificates):
        rng = np.random.default_rng([spec.seed, k])
        cpu0 = time.process_time()
        if cert.kind == "invariant":
            res, inv = certify_invariant(closed, plant, cert, rng)
            if inv is not None:
                invariants[cert.name] = inv
        else:
            res = certify_reach(closed, plant, spec, cert, rng, invariants)
        res["cpu_seconds"] = time.process_time() - cpu0
        res["expect"] = cert.expect
        res["rests_on"] = RESTS_ON_PROVED
        res["ok"] = cert.expect in ("any", res["outcome"])
        if cert.expect_proved is not None:  # the work budget makes the fraction exact: held to 9 digits
            res["expect_proved"] = cert.expect_proved
            res["ok"] = res["ok"] and abs(res["fractions"]["proved"] - cert.expect_proved) <= 1e-9
        results.append(res)
        emit(summary_line(res))
    return {"format": FORMAT, "version": VERSION, "spec": str(spec.path), "plant": plant.id,
            "description": spec.description, "seed": spec.seed, "controller": tree_meta,
            "dynamics": {"state": list(plant.dynamics.state_names), "integrator": plant.dynamics.integrator,
                         "source": plant.dynamics.source, "rests_on": plant.dynamics.rests_on},
            "certificates": results, "seconds": time.monotonic() - t0}


def summary_line(res: dict) -> str:
    exp = "" if res["ok"] else f"  [EXPECTED {res['expect'].upper()}]"
    f = res.get("falsification")
    fs = (f"; Gymnasium: CMA-ES {f['evaluations']} runs, worst score {f['worst_score']:.3g}, {f['failures']} failures"
          if f else "")
    s = res.get("sampling")
    if s:
        fs += f"; {s['samples']} sampled starts, {s['violations']} violations"
    return (f"{res['name']}: {res['outcome']} - {res['summary']}, {res['seconds']:.2f} s ({res['cpu_seconds']:.2f} s "
            f"CPU){fs} [proved: analytic equations, interval arithmetic]{exp}")


# --- invariant ----------------------------------------------------------------------------------------------
def certify_invariant(closed: Closed, plant, cert: PlantCertificate, rng):
    if cert.shape == "sliding":
        return certify_sliding(closed, plant, cert, rng)
    t0 = time.monotonic()
    work = Work(cert.budget)  # cells checked: the same answer under any machine load
    dyn = plant.dynamics
    P = riccati(closed, cert.center, cert.q, cert.r)
    per = np.array(dyn.periodic or [0.0] * dyn.dim, dtype=np.float64)
    inv = largest_invariant(closed, cert.center, P, cert.limits, cert.contains, scales=cert.scales, grid=cert.grid,
                            max_depth=cert.max_depth, max_splits=cert.max_splits, copies=cert.copies, period=per,
                            work=work, rng=rng)
    out = {"name": cert.name, "kind": "invariant", "description": cert.description,
           "shape": f"sublevel set of the LQR Riccati P of the linearisation at {cert.center.tolist()} "
                    f"(Q = diag{list(cert.q)}, R = {cert.r})", "copies": list(cert.copies), "trace": inv.trace,
           "cells": inv.cells, "budget": cert.budget}
    E = inv.ellipsoid
    shrink = None
    if E is not None and cert.shrink_to is not None:
        shrink = _shrink_chain(closed, E, cert, per, work)
        out["shrink"] = shrink
    proved = E is not None and (cert.shrink_to is None or shrink["verdict"] == "proved")
    out["work"] = work.spent
    out["set"] = E.to_dict(dyn.state_names) if E is not None else None
    out["verdict"] = "proved" if proved else inv.verdict
    if inv.counterexample is not None and E is None:
        out["counterexample"] = inv.counterexample
    fal = None
    if proved and cert.falsify:
        fal = _sample_invariant(closed, plant, E, cert, rng)
    out["falsification"] = fal
    falsified = bool(fal and fal["failures"])
    out["outcome"] = ("falsified" if falsified else "certified" if proved else
                      "refuted" if inv.verdict == "refuted" else "unknown")
    if falsified:
        out["verdict"] = "FALSIFIED in Gymnasium: a proved invariant set was left (a bug in the equations or the proof)"
    ext = out["set"]["extent"] if E is not None else {}
    extent = ", ".join(f"{n} in [{a:.3g}, {b:.3g}]" for n, (a, b) in ext.items())
    out["summary"] = (f"ellipsoid r = {E.r:.4g}, " + extent
                      + (f", shrinks into the goal box in {shrink['steps']} steps" if shrink and proved else "")
                      if E is not None else f"no invariant ellipsoid ({inv.verdict})")
    out["seconds"] = time.monotonic() - t0
    return out, ((E, cert.copies, per, shrink) if proved and not falsified else None)


def certify_sliding(closed: Closed, plant, cert: PlantCertificate, rng):
    """A sliding set (certify/sliding_set.py) proved one-step invariant on cells and inside the limits box; beside
    it a float search for a state whose successor leaves it, and Gymnasium runs from states on its faces."""
    from treegen.certify import sliding_set

    t0 = time.monotonic()
    work = Work(cert.budget)  # cell pieces mapped: the same answer under any machine load
    dyn = plant.dynamics
    out = {"name": cert.name, "kind": "invariant", "description": cert.description, "shape": "sliding set: |s| <= "
           "sigma for the tree's switching function s, a box in the sliding dynamics' modal coordinates",
           "budget": cert.budget, "margin": cert.margin, "divisions": list(cert.divisions), "copies": [0]}
    S, res, why = None, None, ""
    cpu0 = time.process_time()
    try:
        S, meta = sliding_set.sliding_set(closed, plant, cert.sigma, cert.radii, cert.margin, rng)
        out["coordinates"] = meta
    except TreegenError as e:  # a tree the set does not read (one leaf, complex poles): unknown, not an error
        why = str(e).removeprefix("sliding set: ")
    if S is not None:
        lo, hi = S.extent()
        if np.any(lo < cert.limits[0]) or np.any(hi > cert.limits[1]):
            why = "the set is not inside the limits box"
        else:
            cex = sliding_set.one_step_counterexample(closed, S, rng)
            if cex is not None:
                out["counterexample"], why = cex, "refuted: a float state of the set steps out of it"
            else:
                res = sliding_set.prove_invariant(closed, plant, S, cert.divisions, max_depth=cert.max_depth,
                                                  max_splits=cert.max_splits, work=work)
                why = "" if res.verdict == "proved" else f"{res.verdict}: a cell's image leaves the set"
                out["bisections"], out["failing_cell"] = res.depth, res.failing_cell
    proved = res is not None and res.verdict == "proved"
    out["proof_cpu_seconds"] = time.process_time() - cpu0  # the design, the float search and the cells
    out["work"] = out["cells"] = work.spent
    out["set"] = S.to_dict(dyn.state_names) if S is not None else None
    out["verdict"] = "proved" if proved else ("refuted" if "counterexample" in out else "unknown") + f": {why}"
    fal = _sample_sliding(closed, plant, S, rng) if proved and cert.falsify else None
    out["falsification"] = fal
    falsified = bool(fal and fal["failures"])
    out["outcome"] = ("falsified" if falsified else "certified" if proved else
                      "refuted" if "counterexample" in out else "unknown")
    if falsified:
        out["verdict"] = "FALSIFIED in Gymnasium: a proved invariant set was left (a bug in the equations or the proof)"
    extent = ", ".join(f"{n} in [{a:.3g}, {b:.3g}]" for n, (a, b) in out["set"]["extent"].items()) if S else ""
    out["summary"] = ((f"sliding set sigma = {S.half[0]:.4g}, radii {', '.join(f'{v:.4g}' for v in S.half[1:])}: "
                       f"{extent}; {work.spent} cell pieces" if proved else f"no invariant sliding set ({why})")
                      if S is not None else f"no sliding set ({why})")
    out["seconds"] = time.monotonic() - t0
    return out, ((S, (0,), np.zeros(dyn.dim), None) if proved and not falsified else None)


def _sample_sliding(closed, plant, S, rng, n: int = 60, steps: int = 200):
    """Gymnasium runs from states on the sliding set's faces: every one must stay in it."""
    worst, fails = 0.0, 0
    for states in gym_runs(plant, closed, S.sample(rng, n, faces=True), steps, stop_at_end=False):
        g = float(S.gauge(np.array(states)).max())
        worst = max(worst, g)
        fails += int(g > 1)
    return {"method": "Gymnasium rollouts from states sampled on the set's faces", "evaluations": n, "steps": steps,
            "worst_score": worst, "failures": fails, "score": "max over the run of max_i |z_i| / half_i; above 1 "
                                                              "is a failure"}


def _shrink_chain(closed, E: Ellipsoid, cert: PlantCertificate, per, work: Work):
    """Prove F(E_i) inside E_(i+1) for shrinking scales until an invariant E_n sits in the shrink_to box."""
    lo, hi = cert.shrink_to
    hw1 = Ellipsoid(E.center, E.P, 1.0).half_widths()
    room = np.minimum(E.center - lo, hi - E.center)
    r_goal = float(np.min((room / hw1) ** 2)) * (1 - 1e-6)
    if r_goal >= E.r:
        return {"verdict": "proved", "steps": 0, "scales": [E.r], "note": "the invariant set is inside the box"}
    scales, r = [E.r], E.r
    for _ in range(cert.shrink_steps or 200):
        if work.exhausted:
            return {"verdict": "unknown (budget)", "steps": len(scales) - 1, "scales": scales}
        ok = False
        for factor in (0.7, 0.85, 0.95, 0.99):
            target = Ellipsoid(E.center, E.P, max(r * factor, r_goal))
            if all(prove_at(closed, shifted(Ellipsoid(E.center, E.P, r), per, k), grid=cert.grid,
                            max_depth=cert.max_depth, max_splits=cert.max_splits, work=work,
                            target=shifted(target, per, k))[0] == "proved" for k in cert.copies):
                r, ok = target.r, True
                break
        if not ok:
            return {"verdict": "unknown", "steps": len(scales) - 1, "scales": scales}
        scales.append(r)
        if r <= r_goal:
            return {"verdict": "proved", "steps": len(scales) - 1, "scales": scales,
                    "note": "each step maps the scale before into the next; the last is invariant (its own "
                            "successor set is inside the one before, and so inside itself)"}
    return {"verdict": "unknown", "steps": len(scales) - 1, "scales": scales}


def _sample_invariant(closed, plant, E: Ellipsoid, cert, rng, n: int = 400, steps: int = 200):
    """Gymnasium runs from states sampled in E (boundary-heavy): every one must stay in E."""
    d = len(E.center)
    Z = rng.normal(size=(n, d))
    Z /= np.linalg.norm(Z, axis=1, keepdims=True)
    Z *= (rng.uniform(0.9, 1.0, size=(n, 1)))
    L = np.linalg.cholesky(np.linalg.inv(E.P / E.r))
    X0 = E.center + Z @ L.T
    worst, fails = 0.0, 0
    for states in gym_runs(plant, closed, X0[: min(n, 60)], steps, stop_at_end=False):
        g = max(E.gauge(s)[0] for s in states)
        worst = max(worst, g)
        fails += int(g > 1)
    return {"method": "Gymnasium rollouts from states sampled near the set's boundary", "evaluations": min(n, 60),
            "steps": steps, "worst_score": worst, "failures": fails,
            "score": "max over the run of (x - c)' P (x - c) / r; above 1 is a failure"}


# --- reach-avoid -------------------------------------------------------------------------------------------------
def certify_reach(closed: Closed, plant, spec: PlantSpec, cert: PlantCertificate, rng, invariants) -> dict:
    t0 = time.monotonic()
    goal, safe = _sets(plant, cert)
    s_lo, s_hi = cert.start
    if cert.sets == "cells" and not np.any(s_lo > s_hi):
        return certify_cells(closed, plant, spec, cert, rng, t0)
    base = {"name": cert.name, "kind": "reach-avoid", "description": cert.description, "horizon": cert.horizon,
            "start": _box(plant, s_lo, s_hi), "goal": _box(plant, *cert.goal) if cert.goal is not None else None,
            "safe": _box(plant, *cert.safe), "into": cert.into}
    if np.any(s_lo > s_hi):
        warnings.warn(f"certificate {cert.name!r}: the start set is empty; nothing is proved")
        return {**base, "verdict": "empty start set (a warning: nothing is proved)", "outcome": "unknown",
                "fractions": {"proved": 0.0, "refuted": 0.0, "unknown": 0.0}, "summary": "empty start set",
                "seconds": time.monotonic() - t0, "falsification": None, "sampling": None}
    into, inv_meta = None, None
    if cert.into is not None:
        if cert.into not in invariants:
            return {**base, "verdict": f"unknown: the invariant set {cert.into!r} is not proved", "outcome": "unknown",
                    "fractions": {"proved": 0.0, "refuted": 0.0, "unknown": 1.0}, "summary": "no invariant set",
                    "seconds": time.monotonic() - t0, "falsification": None, "sampling": None}
        E, copies, per, shrink = invariants[cert.into]
        into = _inside_any(E, copies, per)
        inv_meta = {"certificate": cert.into, "copies": list(copies), "shrink": shrink,
                    **({"r": E.r} if isinstance(E, Ellipsoid) else {"half": E.half.tolist()})}
    cpu0 = time.process_time()
    starts = _initial(s_lo, s_hi, cert.initial_splits)
    outcome = reach_avoid(closed, starts, goal, safe, cert.horizon, into=into, max_depth=cert.max_depth,
                          max_boxes=cert.max_boxes, max_splits=cert.max_splits, work=Work(cert.budget), rng=rng,
                          method="zonotope" if cert.sets == "zonotopes" else "box", generators=cert.generators,
                          max_width=cert.max_width, reuse=cert.reuse, region=cert.reuse_region)
    proof_cpu = time.process_time() - cpu0
    active = s_hi > s_lo
    total = _volume(s_lo, s_hi, active)
    frac = {key: sum(_volume(b[0], b[1], active) for b in getattr(outcome, key)) / total
            for key in ("proved", "refuted", "unknown")}
    proved_all = frac["proved"] >= cert.min_proved - 1e-12
    out = {**base, "fractions": frac, "proof_cpu_seconds": proof_cpu, "rounds": outcome.rounds,
           "boxes_propagated": outcome.boxes_propagated, "budget": cert.budget, "stopped": outcome.stopped,
           "sets": cert.sets, "reuse": cert.reuse, "lemmas_proved": outcome.lemmas_proved,
           "steps_to_goal_max": outcome.max_steps, "joined_invariant": inv_meta,
           "proved_boxes": len(outcome.proved),
           "unknown_boxes": [{"box": _box(plant, lo, hi), "why": why}
                             for lo, hi, why in outcome.unknown[:MAX_LISTED]],
           "refuted_boxes": [{"box": _box(plant, lo, hi), "why": why,
                              "counterexample": replay(plant, closed, x0, cert, goal, safe, into)}
                             for lo, hi, x0, why in outcome.refuted[:20]],
           "unknown_boxes_listed": min(len(outcome.unknown), MAX_LISTED), "unknown_boxes_total": len(outcome.unknown),
           "proved_box_list": [_box(plant, lo, hi) for lo, hi, _ in outcome.proved[:MAX_PROVED_LISTED]],
           "proved_boxes_listed": min(len(outcome.proved), MAX_PROVED_LISTED),
           "sample_trajectories": _samples(closed, s_lo, s_hi, goal, safe, cert.horizon, into, rng)}
    if inv_meta is not None:
        E = invariants[cert.into][0]
        out["joined_invariant_set"] = ({"center": E.center.tolist(), "P": E.P.tolist(), "r": E.r,
                                        "centers": [shifted(E, per, k).center.tolist() for k in copies]}
                                       if isinstance(E, Ellipsoid) else E.to_dict(plant.dynamics.state_names))
    # the Gymnasium checks: CMA-ES over the whole start set, uniform samples over the proved boxes
    fal = samp = None
    if cert.falsify and spec.falsify_evaluations:
        fal = falsify_env(plant, closed, s_lo, s_hi, goal, safe, cert.horizon, into, spec.falsify_evaluations,
                          spec.seed)
        fal["in_proved_boxes"] = [x for x in fal["failing_starts"] if _in_boxes(x, outcome.proved)]
        fal["failures_in_proved"] = len(fal["in_proved_boxes"])
    if cert.falsify and spec.falsify_samples and outcome.proved:
        samp = sample_proved(plant, closed, outcome.proved, goal, safe, cert.horizon, into, spec.falsify_samples, rng)
    out["falsification"], out["sampling"] = fal, samp
    falsified = bool((fal and fal["failures_in_proved"]) or (samp and samp["violations"]))
    if falsified:
        out["verdict"] = ("FALSIFIED in Gymnasium: a start in a proved box breaks the claim (a bug in the equations "
                          "or the proof)")
        out["outcome"] = "falsified"
    else:
        out["verdict"] = ("proved" if frac["proved"] >= 1 - 1e-12 else
                          f"proved for {100 * frac['proved']:.4g}% of the start set")
        out["outcome"] = ("certified" if proved_all else "refuted" if frac["refuted"] > 0 else "unknown")
    claim = (f"every trajectory from the proved part of the start set stays in the safe set and is in the goal"
             f"{' and the invariant set ' + repr(cert.into) if cert.into else ''} within {cert.horizon} steps"
             if goal is not None else f"every trajectory stays in the safe set for {cert.horizon} steps")
    if inv_meta is not None and goal is not None:
        claim += ", and stays in that invariant set forever"
        if inv_meta["shrink"] and inv_meta["shrink"]["steps"]:
            claim += (f" (and within {inv_meta['shrink']['steps']} more steps inside the invariant set's smallest "
                      f"proved scale, inside the goal box, forever)")
    out["proved"] = claim if frac["proved"] > 0 else "nothing"
    out["summary"] = (f"proved {100 * frac['proved']:.4g}%, refuted {100 * frac['refuted']:.4g}%, unknown "
                      f"{100 * frac['unknown']:.4g}% of the start set ({len(outcome.proved)} boxes proved, "
                      f"{len(outcome.unknown)} unknown)" +
                      (f", goal within {outcome.max_steps} steps" if goal is not None else f", {cert.horizon} steps"))
    out["seconds"] = time.monotonic() - t0
    return out


def certify_cells(closed: Closed, plant, spec: PlantSpec, cert: PlantCertificate, rng, t0: float) -> dict:
    """Safety of the whole start box on grid cells in switching coordinates (plant_cells.py): for `horizon` steps,
    or for all time when the reached cells close into an invariant set; beside it CMA-ES and samples in Gymnasium."""
    from treegen.certify.plant_cells import CellAbstraction, Grid, switching_coordinates

    from treegen.certify.plant_cells import CellResult

    _, safe = _sets(plant, cert)
    s_lo, s_hi = cert.start
    cpu0 = time.process_time()
    try:
        coords, meta = switching_coordinates(closed, plant)
        ab = CellAbstraction(closed, plant, coords, Grid(np.zeros(len(s_lo)), np.array(cert.cell_widths)),
                             max_splits=cert.max_splits)
    except TreegenError as e:  # a tree the method does not read (an affine leaf, products): unknown, not an error
        coords, meta, r = None, {}, CellResult("not applicable", 0, 0, 0, why=str(e).removeprefix("cells: "))
    else:
        run = ab.fixpoint if cert.cell_fixpoint else ab.steps
        args = () if cert.cell_fixpoint else (cert.horizon,)
        r = run(s_lo, s_hi, safe.lo, safe.hi, *args, budget=cert.budget, max_cells=cert.max_cells)
    proof_cpu = time.process_time() - cpu0
    ok = r.verdict in ("invariant", "safe")
    frac = {"proved": 1.0 if ok else 0.0, "refuted": 0.0, "unknown": 0.0 if ok else 1.0}
    steps = "all time" if r.verdict == "invariant" else f"{r.rounds} steps"
    out = {"name": cert.name, "kind": "reach-avoid", "description": cert.description, "horizon": cert.horizon,
           "start": _box(plant, s_lo, s_hi), "goal": None, "safe": _box(plant, *cert.safe), "into": None,
           "sets": "cells", "fractions": frac, "proof_cpu_seconds": proof_cpu, "budget": cert.budget,
           "work": r.images,
           "cells": {"verdict": r.verdict, "why": r.why, "fixpoint": cert.cell_fixpoint,
                     "steps_proved_safe": None if r.verdict == "invariant" else r.rounds,
                     "cells": r.cells, "start_cells": r.start_cells, "cell_images": r.images,
                     "cell_widths": list(cert.cell_widths),
                     "coordinates": None if coords is None else coords.T.tolist(), **meta,
                     "state_hull": (None if r.x_lo is None or not np.all(np.isfinite(r.x_lo))
                                    else _box(plant, r.x_lo, r.x_hi)), "unsafe_cell_hull": r.unsafe_cell},
           "proved_box_list": [_box(plant, s_lo, s_hi)] if ok else [],
           "unknown_boxes": [] if ok else [{"box": _box(plant, s_lo, s_hi), "why": r.why or r.verdict}],
           "refuted_boxes": [], "unknown_boxes_total": 0 if ok else 1, "proved_boxes": int(ok),
           "sample_trajectories": _samples(closed, s_lo, s_hi, None, safe, cert.horizon, None, rng)}
    fal = samp = None
    if cert.falsify and spec.falsify_evaluations:
        fal = falsify_env(plant, closed, s_lo, s_hi, None, safe, cert.horizon, None, spec.falsify_evaluations,
                          spec.seed)
        fal["failures_in_proved"] = fal["failures"] if ok else 0
    if cert.falsify and spec.falsify_samples and ok:
        samp = sample_proved(plant, closed, [(s_lo, s_hi, None)], None, safe, cert.horizon, None,
                             spec.falsify_samples, rng)
    out["falsification"], out["sampling"] = fal, samp
    if (fal and fal["failures_in_proved"]) or (samp and samp["violations"]):
        out["verdict"] = ("FALSIFIED in Gymnasium: a start in the proved box breaks the claim (a bug in the "
                          "equations or the proof)")
        out["outcome"] = "falsified"
    else:
        out["verdict"] = "proved" if ok else f"unknown: {r.why or r.verdict}"
        out["outcome"] = "certified" if ok and frac["proved"] >= cert.min_proved - 1e-12 else "unknown"
    out["proved"] = (("every trajectory from the start box stays in the safe set for all time (the reached cells "
                      "are an invariant set)") if r.verdict == "invariant" else
                     f"every trajectory from the start box stays in the safe set for {cert.horizon} steps"
                     if ok else "nothing")
    out["summary"] = (f"the cells do not apply to this tree: {r.why}" if r.verdict == "not applicable" else
                      f"{'proved' if ok else 'not proved'} for the whole start box on cells: safe for {steps}"
                      f" ({r.cells} cells, {r.images} cell images{'' if ok else ', ' + (r.why or r.verdict)})")
    out["seconds"] = time.monotonic() - t0
    return out


def _samples(closed, lo, hi, goal, safe, horizon, into, rng, n: int = 6) -> list:
    """A few float trajectories of the equations from the start set (corners, centre, random), up to the goal."""
    X0 = np.vstack([lo, hi, (lo + hi) / 2, rng.uniform(lo, hi, size=(n - 3, len(lo)))])
    _, reached, unsafe = check_trajectories(closed, X0, goal, safe, horizon, into)
    T = closed.float_run(X0, horizon)
    ends = np.where(reached >= 0, reached, np.where(unsafe >= 0, unsafe, horizon))
    return [T[i, : int(ends[i]) + 1].tolist() for i in range(len(X0))]


def _initial(lo, hi, splits: int):
    boxes = [(lo.copy(), hi.copy())]
    for _ in range(splits):
        nxt = []
        for a, b in boxes:
            w = b - a
            j = int(np.argmax(w))
            if w[j] <= 0:
                nxt.append((a, b))
                continue
            m = (a[j] + b[j]) / 2
            b1, a2 = b.copy(), a.copy()
            b1[j], a2[j] = m, m
            nxt += [(a, b1), (a2, b)]
        boxes = nxt
    return boxes


def _inside_any(E: Ellipsoid, copies, per):
    shifted_sets = [shifted(E, per, k) for k in copies]

    def inside(lo, hi):
        ok = np.zeros(len(lo), dtype=bool)
        for S in shifted_sets:
            ok |= S.holds(lo, hi)
        return ok
    return inside


def _in_boxes(x, boxes) -> bool:
    x = np.asarray(x)
    return any(np.all((lo <= x) & (x <= hi)) for lo, hi, _ in boxes)


def _box(plant, lo, hi) -> dict:
    return {n: [float(a), float(b)] for n, a, b in zip(plant.dynamics.state_names, lo, hi)}


# --- Gymnasium ---------------------------------------------------------------------------------------------------
def gym_states(plant, closed: Closed, x0, steps: int, env=None, stop_at_end: bool = True):
    """The states Gymnasium's own env.step visits from state x0 (set as reset() would leave it) under the tree."""
    return gym_runs(plant, closed, [x0], steps, [env or plant.make_env()], stop_at_end)[0]


def gym_runs(plant, closed: Closed, X0, steps: int, envs=None, stop_at_end: bool = True) -> list:
    """gym_states from each start in X0, one env each (made if not given), stepped in lockstep so that the tree
    reads every run's observation in one batch a step (its output is row by row, so each run is as alone)."""
    envs = list(envs) if envs is not None else []
    envs += [plant.make_env() for _ in range(len(X0) - len(envs))]
    obs, runs = [], []
    for env, x0 in zip(envs, X0):
        env.reset(seed=0)
        env.state = np.array(x0, dtype=np.float64)
        obs.append(closed.dyn.float_observe(np.asarray(x0, dtype=np.float64)[None, :])[0].astype(np.float32))
        runs.append([np.array(x0, dtype=np.float64)])
    live = list(range(len(X0)))
    for _ in range(steps):
        if not live:
            break
        acts = closed.tree.float_action(np.array([obs[i] for i in live]).astype(np.float64))
        nxt = []
        for i, a in zip(live, acts):
            action = int(a) if plant.action.is_discrete else np.array([a], dtype=np.float32)
            obs[i], _, terminated, _, _ = envs[i].step(action)
            runs[i].append(np.array(envs[i].state, dtype=np.float64))
            if not (terminated and stop_at_end):  # the episode ends here (MountainCar's goal, CartPole's fall)
                nxt.append(i)
        live = nxt
    return runs


def _score(states, goal: SetBox | None, safe: SetBox, horizon: int, into) -> float:
    """Above 1 is a failure: max over the run of the safe-set gauge; not in the goal by the horizon adds 1."""
    X = np.array(states)
    mid, half = (safe.lo + safe.hi) / 2, np.maximum((safe.hi - safe.lo) / 2, 1e-300)
    lo, hi, _ = safe.shift(X, X)
    gauge = np.max(np.abs(lo - mid) / half, axis=1)
    if goal is None:
        return float(gauge.max())
    inside = goal.contains_points(X)
    if into is not None:
        inside &= into(X, X)
    hit = np.flatnonzero(inside)
    if not len(hit):
        return float(max(gauge.max(), 1.0 + 1e-9 + 0.001 * float(np.min(np.abs(X - (goal.lo + goal.hi) / 2)))))
    k = int(hit[0])
    return float(max(gauge[: k + 1].max(), 0.999 * k / max(horizon, 1)))


def falsify_env(plant, closed, s_lo, s_hi, goal, safe, horizon, into, budget: int, seed: int) -> dict:
    """CMA-ES (the `cma` library) over start states in the start box, each run in Gymnasium; the worst case."""
    import cma

    t0 = time.monotonic()
    active = np.flatnonzero(s_hi > s_lo)
    envs = [plant.make_env()]
    fails, evals, worst = [], 0, (-1.0, None)

    def decode(p):
        x = s_lo.copy()
        x[active] = s_lo[active] + (np.clip(p, -1, 1) + 1) / 2 * (s_hi - s_lo)[active]
        return x

    def run(X0):
        envs.extend(plant.make_env() for _ in range(len(X0) - len(envs)))
        return [_score(states, goal, safe, horizon, into) for states in gym_runs(plant, closed, X0, horizon, envs)]

    if len(active) == 0:
        x0 = s_lo.copy()
        s = run([x0])[0]
        evals, worst = 1, (s, x0)
        fails = [x0.tolist()] if s > 1 else []
    else:
        dim = max(len(active), 2)  # cma needs two variables; a 1-d start set gets a dummy one
        es = cma.CMAEvolutionStrategy(np.zeros(dim), 0.5, {"seed": int(seed) + 1, "bounds": [-1, 1], "verbose": -9,
                                                           "maxfevals": budget, "tolfun": 0, "tolx": 1e-12})
        while evals < budget:
            sols = es.ask()
            fits = []
            X0 = [decode(np.asarray(p)[: len(active)]) for p in sols]
            for x0, s in zip(X0, run(X0)):
                evals += 1
                if s > 1:
                    fails.append(x0.tolist())
                if s > worst[0]:
                    worst = (s, x0)
                fits.append(-s)
            es.tell(sols, fits)
    return {"optimizer": "CMA-ES (cma) over the start set, every run in Gymnasium's env.step", "budget": budget,
            "evaluations": evals, "worst_score": float(worst[0]), "worst_start": np.asarray(worst[1]).tolist(),
            "failures": len(fails), "failing_starts": fails[:20], "seconds": time.monotonic() - t0,
            "score": "max(safe-set gauge, steps to the goal / horizon); not in the goal by the horizon scores > 1"}


def sample_proved(plant, closed, proved, goal, safe, horizon, into, n: int, rng) -> dict:
    """Uniform start states over the proved boxes (by volume), each run in Gymnasium: none may break the claim."""
    lo = np.array([b[0] for b in proved])
    hi = np.array([b[1] for b in proved])
    w = np.prod(np.where(hi > lo, hi - lo, 1.0), axis=1)
    pick = rng.choice(len(proved), size=n, p=w / w.sum())
    X0 = rng.uniform(lo[pick], hi[pick])
    ok, _, _ = check_trajectories(closed, X0, goal, safe, horizon, into)  # the equations, vectorised
    gym_bad = [x.tolist() for x, states in zip(X0[: min(n, 50)], gym_runs(plant, closed, X0[: min(n, 50)], horizon))
               if _score(states, goal, safe, horizon, into) > 1]
    return {"samples": n, "violations": int((~ok).sum()) + len(gym_bad), "equation_runs": n,
            "gymnasium_runs": min(n, 50), "gymnasium_violations": gym_bad[:10]}


def replay(plant, closed, x0, cert, goal, safe, into) -> dict:
    """A counterexample start replayed in Gymnasium: where it leaves the safe set or misses the goal."""
    states = gym_states(plant, closed, x0, cert.horizon)
    return {"initial_state": np.asarray(x0).tolist(), "gymnasium_score": _score(states, goal, safe, cert.horizon, into),
            "gymnasium_breaks_the_claim": _score(states, goal, safe, cert.horizon, into) > 1,
            "final_state": states[-1].tolist()}
