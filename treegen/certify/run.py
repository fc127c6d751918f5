"""`treegen certify`: closed-loop certificates of a tree (or the LQR reference law) on MuJoCo's linearised pendulum."""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from treegen import plant as plant_facts
from treegen.certify.falsify import falsify
from treegen.certify.invariant import (Ellipsoid, box_limits, check_scale, containing_r, contractive_P,
                                       controller_fixed_point, disturbance_pnorm, limits_r, plant_limits)
from treegen.certify.model import Plant, estimate_errors, lqr, mujoco_samples
from treegen.certify.pieces import Controller, linear_controller, tree_controller
from treegen.certify.reach import reach
from treegen.certify.spec import RESET_BOX, Certificate, CertifySpec, load_spec
from treegen.errors import TreegenError
from treegen.outputs import final_path

FORMAT = "treegen.certify"
VERSION = 1
SAMPLE_STEPS = 60  # steps of the few MuJoCo trajectories a reach result carries for the report's drawing
SCHEMA = {
    "certificates[]": "name, kind (invariant | reach), verdict, certified (bool: proved, conditional on the "
                      "disturbance set, and not falsified), expect, ok, set, contains_reset_box, disturbance, "
                      "seconds, falsification, proved, assumed; invariant: pieces, bisection, counterexample; reach: "
                      "reach, into (entered_at_step: the tube plus that invariant set is invariant); disturbance.status "
                      "says whether W is proved (interval arithmetic on the equations of motion) or sampled",
    "plant": "the linear model x+ = A (x - x0) + B (u - u0) + x0 + c + w with its provenance",
}
ASSUMED_SAMPLED = ("w(x) = mj_step(x, u(x)) - (A x + B u(x) + c) stays in the disturbance set for every state of "
                   "the set: measured by sampling and local maximisation, times the safety factor, NOT proved")
ASSUMED_INTERVAL = ("the cart-pole equations of motion (treegen/certify/dynamics.py, every parameter read from the "
                    "MjModel) with MuJoCo's RK4 are what mj_step computes: cross-checked on random states (qacc to "
                    "1e-13, one control period to 1e-15), not proved; MuJoCo's own float rounding is taken as at most "
                    "1e-12 per coordinate (measured below 1e-15) and added to W. Given that, W covering w(x) over the "
                    "set IS proved (outward-rounded interval arithmetic)")
PROVED_W = ("w(x) = F(x, u(x)) - (A x + B u(x) + c) lies in W for every x of the set, F the equations' RK4 period in "
            "exact arithmetic: a centred mean-value form in outward-rounded interval arithmetic over sub-boxes covering "
            "the set (joint limits inactive, angles in range, checked on every RK4 stage)")


@dataclass
class CertifyConfig:
    spec: Path
    tree: Path | None = None  # None: the plant's own LQR law (the checker's reference)
    report: Path | None = None
    plant: str | None = None  # an analytic plant's id (overrides the spec's `plant`)


def _plant_spec(cfg: CertifyConfig):
    """The spec as an analytic plant's (treegen.certify.plant_spec), or None for the MuJoCo cart-pole's format."""
    from treegen.certify import plant_spec
    from treegen.resources import read_toml

    if cfg.spec is None:
        if cfg.plant is not None:
            raise TreegenError(f"--plant {cfg.plant}: give a spec (--spec FILE) naming the certificates to prove")
        return None
    data = read_toml(Path(cfg.spec))
    if not plant_spec.is_plant_spec(data) and cfg.plant is None:
        return None
    from treegen import plants
    from treegen.certify import linearised

    pid = cfg.plant or data.get("plant")
    plant = plants.resolve(pid) if isinstance(pid, str) else None  # an id, a plant TOML file or module:factory
    if plant is not None and linearised.applies(plant):
        return linearised.parse(Path(cfg.spec), {**data, "plant": plant.id})
    return plant_spec.parse(Path(cfg.spec), data, plant.id if plant is not None else None)


def run_plant(cfg: CertifyConfig, pspec, emit=print) -> dict:
    """An analytic plant's certificates (treegen.certify.plant_run), or another MuJoCo plant's on its linearisation
    with a sampled W (treegen.certify.linearised), the inputs checked first."""
    from treegen import jsonio, outputs
    from treegen import tree as tree_mod
    from treegen.certify.linearised import LinearisedSpec, run_linearised
    from treegen.certify.plant_run import check_tree, run_plant_certify

    if cfg.tree is None:
        raise TreegenError(f"{pspec.plant.id}: certify a tree file (--lqr is the MuJoCo cart-pole's reference law)")
    t = tree_mod.load(cfg.tree)
    sampled = isinstance(pspec, LinearisedSpec)
    if not sampled:
        check_tree(t, pspec.plant)
    if cfg.report is not None:
        outputs.check_file(cfg.report, fmt=FORMAT, inputs=(cfg.tree, cfg.spec))
    meta = {"kind": "tree", "path": str(cfg.tree), "sha256": t.sha256, "leaves": len(t.leaves), "depth": t.depth}
    report = (run_linearised if sampled else run_plant_certify)(pspec, t, meta, emit)
    if cfg.report is not None:
        outputs.write_file(cfg.report, jsonio.dumps(_jsonable(report)), inputs=(cfg.tree, cfg.spec))
    return report


def _contains(lo, hi, box) -> bool:
    return bool(np.all(lo <= box[0]) and np.all(box[1] <= hi))


def _box_dict(lo, hi) -> dict:
    return {n: [float(a), float(b)] for n, a, b in zip(plant_facts.OBS_NAMES, lo, hi)}


def controller_for(cfg: CertifyConfig, plant: Plant) -> tuple[Controller, dict]:
    if cfg.tree is None:
        K, _ = lqr(plant)
        ctrl = linear_controller(K, "lqr")
        return ctrl, {"kind": "lqr", "description": ctrl.description, "q": [1.0, 10.0, 1.0, 1.0], "r": 1.0}
    from treegen import tree as tree_mod

    t = tree_mod.load(cfg.tree)
    ctrl = tree_controller(t, str(cfg.tree))
    return ctrl, {"kind": "tree", "path": str(final_path(cfg.tree)), "sha256": t.sha256,
                  "description": ctrl.description}


def check_inputs(cfg: CertifyConfig) -> tuple[CertifySpec, object]:
    """Everything a user can get wrong, before the long work: the spec, the tree, the report path."""
    spec = load_spec(cfg.spec)
    tree = None
    if cfg.tree is not None:
        from treegen import tree as tree_mod
        from treegen.certify.pieces import check_inputs as check_tree

        tree = tree_mod.load(cfg.tree)
        check_tree(tree)
    if cfg.report is not None:
        from treegen import outputs

        # a folder, a user's file, another kind of treegen file, an input: refused before any work
        outputs.check_file(cfg.report, fmt=FORMAT, inputs=(cfg.tree, cfg.spec))
    return spec, tree


def run_certify(cfg: CertifyConfig, emit=print) -> dict:
    """Run every certificate of the spec; emit one line each; return (and write) the JSON report."""
    pspec = _plant_spec(cfg)
    if pspec is not None:
        return run_plant(cfg, pspec, emit)
    spec, _ = check_inputs(cfg)
    t0 = time.monotonic()
    plant = Plant.build(eps=spec.eps)
    if spec.disturbance == "interval":
        from treegen.certify.dynamics import cartpole

        plant.equations = cartpole(plant.mujoco)
    ctrl, ctrl_meta = controller_for(cfg, plant)
    results = []
    invariant_sets = {}  # name -> the certified ellipsoid, for a reach certificate's `into`
    for k, cert in enumerate(spec.certificates):
        rng = np.random.default_rng([spec.seed, k])
        cpu0 = time.process_time()
        if cert.kind == "invariant":
            res = certify_invariant(ctrl, plant, spec, cert, rng)
            E = res.pop("_ellipsoid", None)
            if res["certified"]:
                invariant_sets[cert.name] = E
        else:
            res = certify_reach(ctrl, plant, spec, cert, rng, invariant_sets)
        res["cpu_seconds"] = time.process_time() - cpu0  # wall `seconds` swell on a loaded machine; CPU does not
        res["expect"] = cert.expect
        outcome = "certified" if res["certified"] else ("refuted" if res["verdict"].startswith("refuted")
                                                        else "unknown")
        res["outcome"] = outcome
        res["ok"] = cert.expect in ("any", outcome)
        results.append(res)
        emit(summary_line(res))
    report = {"format": FORMAT, "version": VERSION, "schema": SCHEMA, "spec": str(cfg.spec),
              "description": spec.description, "seed": spec.seed, "controller": ctrl_meta,
              "plant": plant.linear.to_dict(), "certificates": results, "seconds": time.monotonic() - t0}
    if cfg.report is not None:
        from treegen import jsonio, outputs

        outputs.write_file(cfg.report, jsonio.dumps(_jsonable(report)), inputs=(cfg.tree, cfg.spec))
    return report


def summary_line(res: dict) -> str:
    f = res.get("falsification")
    fs = (f"; falsification: {f['evaluations']} MuJoCo runs, worst score {f['worst_case']['score']:.3g}, "
          f"{f['failures']} failures" if f else "")
    exp = "" if res["ok"] else f"  [EXPECTED {res['expect'].upper()}]"
    if res.get("pieces_summary"):
        fs = "; pieces: " + ", ".join(f"{n} {k}" for k, n in res["pieces_summary"].items()) + fs
    return (f"{res['name']}: {res['verdict']}{' (certified)' if res['certified'] else ''} - {res['set_summary']}, "
            f"contains reset box: {'yes' if res['contains_reset_box'] else 'no'}, {res['seconds']:.2f} s "
            f"({res['cpu_seconds']:.2f} s CPU){fs}{exp}")


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if np.isfinite(v) else str(v)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


# --- invariant ellipsoid -------------------------------------------------------------------------------------
def certify_invariant(ctrl: Controller, plant: Plant, spec: CertifySpec, cert: Certificate, rng) -> dict:
    t0 = time.monotonic()
    deadline = t0 + cert.seconds
    K, P = lqr(plant, cert.q, cert.r)
    own = cert.center == "controller" or cert.shape == "contractive"
    rest = controller_fixed_point(ctrl, plant) if own else None
    if own and rest is None:
        return _no_rest_state(cert, spec, t0)
    if cert.center == "fixed-point":
        Acl = plant.A - np.outer(plant.B, K)
        center = np.linalg.solve(np.eye(4) - Acl, plant.c)
    elif cert.center == "controller":
        center = rest[0]
    else:
        center = np.zeros(4)
    if cert.shape == "contractive":  # the controller's own law at its rest state, not the reference LQR's
        P = contractive_P(plant.A + np.outer(plant.B, rest[1].k), cert.q, cert.rate)
    E = Ellipsoid(center, P, 1.0)
    r_lo = containing_r(E, *cert.contains)
    r_hi = limits_r(E, plant_limits())
    if cert.within is not None:
        r_hi = min(r_hi, limits_r(E, box_limits(*cert.within)))
    trace, checked = [], {}

    def test(r):
        Er = E.scaled(r)
        if spec.disturbance == "interval":
            from treegen.certify.invariant import find_counterexample

            cex = find_counterexample(ctrl, Er, plant, 0.0, rng, cert.search_samples)  # w = 0 is in every W
            if cex is not None:
                trace.append({"r": r, "verdict": "refuted", "disturbance_P_norm": None})
                checked[r] = ("refuted", {"counterexample": cex}, None, 0.0)
                return "refuted"
            est = interval_disturbance(ctrl, plant, Er, spec)
            wnorm = est["P_norm_bound"] + disturbance_pnorm(Er, spec.push)
        else:
            est = estimate_errors(plant, ctrl.act, Er.sample, Er.to_state, spec.samples, spec.refine_evaluations,
                                  spec.safety_factor, rng, P=P)
            wnorm = est.pnorm + disturbance_pnorm(Er, spec.push)
        verdict, info = check_scale(ctrl, Er, plant, wnorm, rng, cert.search_samples, deadline)
        trace.append({"r": r, "verdict": verdict, "disturbance_P_norm": wnorm})
        checked[r] = (verdict, info, est, wnorm)
        return verdict

    base = {"name": cert.name, "kind": "invariant", "description": cert.description,
            "shape": (f"sublevel set of the LQR Riccati P (Q = diag{list(cert.q)}, R = {cert.r}), centre "
                      f"{cert.center}" if cert.shape == "riccati" else
                      f"sublevel set of the Lyapunov P of the controller's law at its rest state, (M/{cert.rate})' P "
                      f"(M/{cert.rate}) - P = -diag{list(cert.q)}, centre {cert.center}"),
            "contains": _box_dict(*cert.contains),
            "scale_range": {"r_holding_the_box": r_lo, "r_fitting_the_plant": r_hi}}
    if r_lo > r_hi:
        return {**base, "verdict": "refuted (no set of this shape holds the box and fits the plant and `within`)",
                "certified": False, "set": E.scaled(r_hi).to_dict(), "set_summary": "none",
                "contains_reset_box": False, "disturbance": None, "seconds": time.monotonic() - t0,
                "falsification": None, "proved": "nothing", "assumed": _assumed(spec)}
    # Invariance is not monotone in r (a small set cannot absorb W, a large one meets the nonlinearity), so scan a
    # log grid from the smallest set holding the box upwards, then bisect past the last proved grid point.
    grid = np.geomspace(r_lo, r_hi, max(2, cert.scale_grid)) if r_hi > r_lo else np.array([r_lo])
    best, above = None, None
    for r in grid:
        if checked and time.monotonic() > deadline:  # the smallest scale is always tried: it is the answer
            break
        if test(float(r)) == "proved":
            best = float(r)
        elif best is not None:
            above = float(r)
            break
    if best is not None and above is not None:
        lo, hi = best, above
        for _ in range(cert.bisection_steps):
            if time.monotonic() > deadline:
                break
            mid = float(np.sqrt(lo * hi))
            if test(mid) == "proved":
                lo = best = mid
            else:
                hi = mid
    r_show = best if best is not None else r_lo
    verdict, info, est, wnorm = checked[r_show]
    Es = E.scaled(r_show)
    if "pieces" not in info:  # refuted by a counterexample: still say leaf by leaf which pieces are proved
        from treegen.certify.invariant import prove_piece

        info = {**info, "pieces": [prove_piece(pc, Es, plant, wnorm) for pc in ctrl.pieces
                                   if time.monotonic() < deadline]}
        if est is None and spec.disturbance == "interval":
            info["pieces_note"] = ("refuted with w = 0, so no W was computed: these per-leaf bounds are for w = 0, "
                                   "and 'proved' here means proved without any disturbance")
    out = {**base, "_ellipsoid": Es, "verdict": verdict, "set": Es.to_dict(),
           "set_summary": "ellipsoid r = %.4g, |theta - %.3g| <= %.4g, |theta_dot - %.3g| <= %.4g" % (
               r_show, Es.center[1], Es.half_widths()[1], Es.center[3], Es.half_widths()[3]),
           "bisection": trace, "contains_reset_box": bool(Es.gauge(_vertices(*RESET_BOX)).max() <= 1.0),
           "disturbance": _invariant_disturbance(spec, est, wnorm),
           "pieces": [p.to_dict() for p in info.get("pieces", [])],
           "pieces_summary": _count(p.status for p in info.get("pieces", []))}
    if "pieces_note" in info:
        out["pieces_note"] = info["pieces_note"]
    if best is not None:
        out["proved"] = (f"for every x in the set and every w with sqrt(w' P w) <= {wnorm:.4g}, the linear closed "
                         f"loop's successor A x + B u(x) + c + w is in the set (u the controller's exact force; "
                         f"each of {len(ctrl.pieces)} pieces proved by the bounds listed; floating-point linear algebra "
                         f"and LPs with relative margin 1e-7)")
    else:
        out["proved"] = "nothing: the set is not invariant" if verdict == "refuted" else "nothing (unknown)"
    out["assumed"] = _assumed(spec)
    if best is not None and spec.disturbance == "interval":
        out["proved"] += "; and " + PROVED_W
    cex = info.get("counterexample")
    if cex is not None:
        out["counterexample"] = _replay_invariant(ctrl, plant, Es, *cex)
    refuted_above = [r for r in sorted(checked) if best is not None and r > best and "counterexample" in checked[r][1]]
    if refuted_above:  # why the set is not larger: the counterexample at the next scale tried
        r2 = refuted_above[0]
        out["next_scale_counterexample"] = {"r": r2, **_replay_invariant(ctrl, plant, E.scaled(r2),
                                                                          *checked[r2][1]["counterexample"])}
    if best is None:  # the upright rest state, replayed with w = 0: where a constant leaf's push shows first
        out["rest_state_replay"] = _replay_invariant(ctrl, plant, Es, np.zeros(4), np.zeros(4))
    fal = None
    if cert.falsify and spec.falsify_evaluations:
        fal = falsify(plant, ctrl.act, lambda Z: Es.to_state(np.atleast_2d(Z) * Es.s), 4, Es.gauge, spec.push,
                      spec.falsify_steps, spec.falsify_evaluations, spec.seed,
                      deadline=time.monotonic() + cert.seconds).to_dict()
    out["falsification"] = fal
    out["certified"] = bool(best is not None and (fal is None or fal["failures"] == 0))
    if best is not None and fal is not None and fal["failures"]:
        out["verdict"] = "falsified by MuJoCo (a bug in the model or in W)"
    out["seconds"] = time.monotonic() - t0
    return out


def _no_rest_state(cert: Certificate, spec: CertifySpec, t0: float) -> dict:
    """The controller's own ellipsoid needs an affine piece holding its fixed point; without one nothing is proved."""
    return {"name": cert.name, "kind": "invariant", "description": cert.description,
            "verdict": "unknown (no affine piece holds its own fixed point: the controller has no rest state to "
                       "centre its own ellipsoid on)", "certified": False,
            "set": {"kind": "none", "description": "no set: the controller has no rest state"}, "set_summary": "none",
            "contains_reset_box": False, "disturbance": None, "seconds": time.monotonic() - t0, "falsification": None,
            "proved": "nothing", "assumed": _assumed(spec)}


def _assumed(spec: CertifySpec) -> str:
    return ASSUMED_INTERVAL if spec.disturbance == "interval" else ASSUMED_SAMPLED


def _invariant_disturbance(spec: CertifySpec, est, wnorm: float) -> dict:
    out = {"kind": "P-ball: sqrt(w' P w) <= bound", "bound": wnorm,
           "external_push_box_half_width": spec.push.tolist()}
    if spec.disturbance == "sampled":
        return {**out, "linearisation_error": est.to_dict(), "status": "estimated by sampling (not proved)"}
    if est is None:
        return {**out, "status": "not needed: refuted with w = 0"}
    return {**out, "linearisation_error": est, "status": "proved by interval arithmetic on the equations of motion "
            "(the equations cross-checked against MuJoCo, not proved to be MuJoCo's)"}


def interval_disturbance(ctrl: Controller, plant: Plant, E: Ellipsoid, spec: CertifySpec) -> dict:
    """The proved P-norm bound of w over the set, per piece that may meet it; the largest is W."""
    from treegen.certify.dynamics import ellipsoid_remainder

    pieces = []
    for pc in ctrl.pieces:
        if any(-E.support(-h) > g + 1e-9 * (1 + abs(g)) for h, g in zip(pc.H, pc.g)):
            continue  # the piece misses the set
        rb = ellipsoid_remainder(plant.equations, plant, E.center, E.P, E.Ph, E.r, pc.H, pc.g, pc.k, pc.b, pc.u_err,
                                 grid=spec.grid, rounds=spec.refine_rounds)
        pieces.append({"leaf": pc.leaf, "part": pc.part, **rb.to_dict()})
    worst = max(pieces, key=lambda p: p["P_norm_bound"]) if pieces else None
    return {"method": "interval", "P_norm_bound": worst["P_norm_bound"] if worst else 0.0,
            "grid": spec.grid, "refine_rounds": spec.refine_rounds, "pieces": len(pieces),
            "boxes": sum(p["boxes"] for p in pieces), "worst_piece": worst}


def _count(items) -> dict:
    out: dict = {}
    for it in items:
        out[it] = out.get(it, 0) + 1
    return dict(sorted(out.items()))


def _vertices(lo, hi) -> np.ndarray:
    return np.array(list(itertools.product(*zip(lo, hi))))


def _replay_invariant(ctrl: Controller, plant: Plant, E: Ellipsoid, x, w) -> dict:
    u = float(ctrl.act(x[None, :])[0])
    leaf = int(ctrl.leaf_of(x[None, :])[0]) if ctrl.leaf_of is not None else 0
    nominal = plant.linear_step(x, u)[0]
    worst = nominal + w
    mj = plant.mujoco_step(x, u)[0]
    return {"state": x.tolist(), "leaf": leaf, "force": u, "w": w.tolist(), "state_gauge": float(E.gauge(x)[0]),
            "linear_successor": worst.tolist(), "linear_successor_gauge": float(E.gauge(worst)[0]),
            "linear_successor_without_w": nominal.tolist(), "linear_successor_without_w_gauge":
            float(E.gauge(nominal)[0]), "mujoco_successor": mj.tolist(), "mujoco_successor_gauge":
            float(E.gauge(mj)[0]), "mujoco_leaves_the_set": bool(E.gauge(mj)[0] > 1),
            "note": "gauge = sqrt((x - centre)' P (x - centre) / r); above 1 is outside the set"}


# --- bounded-horizon reachability ------------------------------------------------------------------------------
def certify_reach(ctrl: Controller, plant: Plant, spec: CertifySpec, cert: Certificate, rng,
                  invariant_sets: dict | None = None) -> dict:
    t0 = time.monotonic()
    lo, hi = cert.box
    terminal = (invariant_sets or {}).get(cert.into) if cert.into else None
    res = reach(ctrl, plant, lo, hi, cert.steps, plant_facts.THETA_LIMIT, spec.safety_factor,
                max(50, spec.samples // 4), rng, max_sets=cert.max_sets, max_splits=cert.max_splits,
                deadline=t0 + cert.seconds, extra_w=spec.push,
                equations=getattr(plant, "equations", None) if spec.disturbance == "interval" else None,
                terminal=terminal, mix_force=cert.mix_force)
    verdict = res.verdict
    out = {"name": cert.name, "kind": "reach", "description": cert.description, "initial_box": _box_dict(lo, hi),
           "steps": cert.steps, "reach": res.to_dict(), "contains_reset_box": _contains(lo, hi, RESET_BOX)}
    if res.hull:
        h = np.array(res.hull)
        ext_lo, ext_hi = np.minimum(lo, h[:, :, 0].min(axis=0)), np.maximum(hi, h[:, :, 1].max(axis=0))
    else:
        ext_lo, ext_hi = lo, hi
    out["set"] = {"kind": "reachable tube", "description": f"union of the zonotopes of steps 0..{res.steps_done}",
                  "extent": _box_dict(ext_lo, ext_hi)}
    out["set_summary"] = (f"{res.steps_done}/{cert.steps} steps, |theta| <= "
                          f"{max(abs(v) for v in np.ravel(res.theta_bounds)) if res.theta_bounds else 0:.4g}")
    out["disturbance"] = {"kind": "box per step", "status": "estimated by sampling each step's sets (not proved)"
                          if spec.disturbance == "sampled" else "proved per step by interval arithmetic on the "
                          "equations of motion over each set's box (the equations cross-checked, not proved)",
                          "safety_factor": spec.safety_factor, "external_push_box_half_width": spec.push.tolist(),
                          "max_box_half_width": out["reach"]["max_disturbance_box_half_width"]}
    if verdict != "proved":
        cex = _nominal_violation(ctrl, plant, lo, hi, cert.steps, rng)
        if cex is not None:
            verdict = "refuted (the nominal linear model falls)"
            out["counterexample"] = cex
    out["verdict"] = verdict
    out["proved"] = (f"for every initial state in the box and every w in the per-step boxes, |theta| <= "
                     f"{plant_facts.THETA_LIMIT} for {cert.steps} steps of the linear closed loop"
                     if verdict == "proved" else "nothing")
    if cert.into:
        out["into"] = {"certificate": cert.into, "available": terminal is not None,
                       "entered_at_step": res.entered_at_step}
    if verdict == "proved" and res.entered_at_step is not None:
        j = res.entered_at_step
        out["proved"] = (f"for every initial state in the box and every w in the per-step boxes (then in the "
                         f"invariant set's W), the linear closed loop is inside the invariant set {cert.into!r} by "
                         f"step {j} and never leaves it, so |theta| <= {plant_facts.THETA_LIMIT} for ALL time: the "
                         f"tube of steps 0..{j - 1} together with that set is an invariant set holding the box")
        out["set"]["description"] = (f"an invariant set: the zonotopes of steps 0..{j - 1} together with the "
                                     f"ellipsoid of {cert.into!r} (entered at step {j})")
        out["set_summary"] = f"invariant: tube of {j} steps into {cert.into!r}, " + out["set_summary"]
    if verdict == "proved" and spec.disturbance == "interval":
        out["proved"] += "; and " + PROVED_W
    out["assumed"] = _assumed(spec)
    fal = None
    if cert.falsify and spec.falsify_evaluations:
        fal = falsify(plant, ctrl.act, lambda p: lo + (np.clip(p, -1, 1) + 1) / 2 * (hi - lo), 4, None, spec.push,
                      cert.steps, spec.falsify_evaluations, spec.seed,
                      deadline=time.monotonic() + cert.seconds).to_dict()
    out["falsification"] = fal
    out["certified"] = bool(verdict == "proved" and (fal is None or fal["failures"] == 0))
    if verdict == "proved" and fal is not None and fal["failures"]:
        out["verdict"] = "falsified by MuJoCo (a bug in the model or in W)"
    out["sample_trajectories"] = mujoco_samples(ctrl.act, plant, lo, hi, min(cert.steps, SAMPLE_STEPS), rng)
    out["seconds"] = time.monotonic() - t0
    return out


def _nominal_violation(ctrl: Controller, plant: Plant, lo, hi, steps: int, rng, n: int = 2000):
    """A start in the box whose nominal (w = 0) linear trajectory passes |theta| > limit, replayed in MuJoCo."""
    X0 = rng.uniform(lo, hi, size=(n, 4))
    X = X0.copy()
    for k in range(steps):
        X = plant.linear_step(X, ctrl.act(X))
        bad = np.flatnonzero(np.abs(X[:, 1]) > plant_facts.THETA_LIMIT)
        if len(bad):
            x0 = X0[bad[0]]
            y, fell_at = x0.copy(), None
            for j in range(steps):
                y = plant.mujoco_step(y, ctrl.act(y[None, :]))[0]
                if abs(y[1]) > plant_facts.THETA_LIMIT:
                    fell_at = j + 1
                    break
            return {"initial_state": x0.tolist(), "linear_model_falls_at_step": k + 1,
                    "linear_state_then": X[bad[0]].tolist(), "mujoco_falls_at_step": fell_at,
                    "mujoco_falls": fell_at is not None,
                    "fraction_of_sampled_starts_falling_by_then": float(len(bad) / n)}
    return None
