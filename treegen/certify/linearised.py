"""`treegen certify` on a MuJoCo plant other than the cart-pole: the tree on the plant's linearisation around its
upright rest state, with the disturbance bound W estimated by sampling MuJoCo's residuals. Sampled W, not proved.

The certified loop is x+ = A x + B u(x) + c + w with u the tree on a stand-in observation that is affine in the state
(sin theta read as theta, cos theta as 1): the plant's own `Plant.certify.linearisation`, read as a
certify/pieces.StateMap. w(x) = mj_step(x, tree(obs(x))) - (A x + B u(x) + c) carries both MuJoCo's nonlinearity
and the stand-in's error; W is its sampled maximum times the safety factor (certify/model.estimate_errors), so
every result holds only if every residual lies in that W, which is not proved.
The ellipsoid proof itself is certify/invariant.py's, the one the InvertedPendulum certificates use.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from treegen.certify.falsify import falsify
from treegen.certify.invariant import (Ellipsoid, box_limits, check_scale, containing_r, contractive_P,
                                       controller_fixed_point, limits_r)
from treegen.certify.model import Plant, estimate_errors, mujoco_samples
from treegen.certify.pieces import Controller, StateMap, tree_pieces
from treegen.errors import TreegenError
from treegen.plants.dynamics import LINEARISED, NONE, Linearisation

SAMPLED_W = "sampled W, not proved"
RESTS_ON = (f"{SAMPLED_W}: MuJoCo's linearisation around upright (central differences of mj_step over one control "
            "period), with every residual w(x) = mj_step(x, tree(obs(x))) - (A x + B u(x) + c) assumed to lie in W, "
            "the maximum measured by sampling the set and local maximisation times the safety factor; nothing "
            "proves that it does")


_TOP = {"description", "seed", "plant", "model", "falsification", "certificate"}
_MODEL = {"disturbance", "samples", "refine_evaluations", "safety_factor", "eps"}
_CERT = {"name", "kind", "description", "expect", "falsify", "rate", "q", "contains", "within", "scale_grid",
         "search_samples"}
EXPECT = ("certified", "refuted", "unknown", "any")


@dataclass
class LinearisedCertificate:
    name: str
    contains: tuple
    within: tuple
    q: tuple
    description: str = ""
    expect: str = "certified"
    falsify: bool = True
    rate: float = 0.99
    scale_grid: int = 4
    search_samples: int = 2000


@dataclass
class LinearisedSpec:
    path: Path
    plant: object
    lin: Linearisation
    description: str = ""
    seed: int = 0
    samples: int = 2000
    refine_evaluations: int = 200
    safety_factor: float = 2.0
    eps: float = 1e-6
    falsify_evaluations: int = 60
    falsify_steps: int = 50
    certificates: list = None


def applies(plant) -> bool:
    """Whether this module certifies the plant (on its linearisation), or refuses it with the plant's reason."""
    return plant.certify.kind in (LINEARISED, NONE)


def stand_in(lin: Linearisation) -> StateMap:
    """The linearisation's stand-in observation as the map the tree's pieces are read through."""
    return StateMap(np.array(lin.obs_matrix, dtype=np.float64), np.array(lin.obs_offset, dtype=np.float64),
                    np.array(lin.state_bound, dtype=np.float64))


def parse(path: Path, data: dict) -> LinearisedSpec:
    """Check every field; a mistake is a TreegenError naming the file and the field."""
    from treegen import plants
    from treegen.certify.plant_spec import _box
    from treegen.certify.spec import _int, _keys, _num, _str, _table

    def fail(where, msg):
        raise TreegenError(f"{path}: {where}: {msg}")

    pid = data["plant"]
    plant = plants.get(pid)
    if plant.certify.kind == NONE:
        fail("plant", f"{pid} has no analytic dynamics, and no linearisation to certify on: {plant.certify.reason}")
    _keys(data, _TOP, "top level", fail)
    lin = plant.certify.linearisation
    spec = LinearisedSpec(path=path, plant=plant, lin=lin, description=_str(data, "description", "", "top level", fail),
                          seed=_int(data, "seed", 0, 0, 2**32 - 1, "top level", fail), certificates=[])
    model = _table(data, "model", fail)
    _keys(model, _MODEL, "[model]", fail)
    if _str(model, "disturbance", None, "[model]", fail) != "sampled":
        fail("[model]: disturbance", f"{model['disturbance']!r}: {pid}'s W can only be sampled (\"sampled\"); a "
             f"proved W needs the plant's equations, which only the InvertedPendulum cart-pole has")
    spec.samples = _int(model, "samples", 2000, 10, 10**6, "[model]", fail)
    spec.refine_evaluations = _int(model, "refine_evaluations", 200, 0, 10**5, "[model]", fail)
    spec.safety_factor = _num(model, "safety_factor", 2.0, 1.0, 1e3, "[model]", fail)
    spec.eps = _num(model, "eps", 1e-6, 1e-12, 1e-2, "[model]", fail)
    fal = _table(data, "falsification", fail)
    _keys(fal, {"evaluations", "steps"}, "[falsification]", fail)
    spec.falsify_evaluations = _int(fal, "evaluations", 60, 0, 10**6, "[falsification]", fail)
    spec.falsify_steps = _int(fal, "steps", 50, 1, 10**4, "[falsification]", fail)
    raw = data.get("certificate", [])
    if not isinstance(raw, list) or not raw:
        fail("certificate", "needs at least one [[certificate]] table")
    d = len(lin.state_names)
    for k, c in enumerate(raw):
        where = f"certificate[{k}]"
        if not isinstance(c, dict):
            fail(where, "expected a table")
        _keys(c, _CERT, where, fail)
        if _str(c, "kind", None, where, fail) != "invariant":
            fail(f"{where}: kind", f"{c['kind']!r}: on a linearisation with a sampled W only \"invariant\" is offered")
        q = c.get("q", [1.0] * d)
        if not (isinstance(q, list) and len(q) == d and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                            and 0 < v < 1e9 for v in q)):
            fail(f"{where}: q", f"expected {d} positive numbers, one per state ({', '.join(lin.state_names)})")
        cert = LinearisedCertificate(
            name=_str(c, "name", None, where, fail), description=_str(c, "description", "", where, fail),
            contains=_box(c, "contains", lin, where, fail, in_range=True),
            within=_box(c, "within", lin, where, fail, default=(lin.state_low, lin.state_high), in_range=True),
            q=tuple(float(v) for v in q), expect=_str(c, "expect", "certified", where, fail),
            rate=_num(c, "rate", 0.99, 1e-3, 1.0 - 1e-9, where, fail),
            scale_grid=_int(c, "scale_grid", 4, 1, 64, where, fail),
            search_samples=_int(c, "search_samples", 2000, 10, 10**6, where, fail))
        if cert.expect not in EXPECT:
            fail(f"{where}: expect", f"{cert.expect!r} is not one of {', '.join(EXPECT)}")
        falsify_flag = c.get("falsify", True)
        if not isinstance(falsify_flag, bool):
            fail(f"{where}: falsify", "expected true or false")
        cert.falsify = falsify_flag
        spec.certificates.append(cert)
    return spec


def _observe(plant, mj, X) -> np.ndarray:
    """The plant's own observation of states X (qpos then qvel), the constraint force from mj_forward."""
    import mujoco

    nq = mj.model.nq
    cf = np.empty((len(X), mj.model.nv))
    for i, x in enumerate(X):
        mujoco.mj_resetData(mj.model, mj.data)
        mj.data.qpos[:], mj.data.qvel[:] = x[:nq], x[nq:]
        mujoco.mj_forward(mj.model, mj.data)
        cf[i] = mj.data.qfrc_constraint
    return plant.mujoco.observe({"qpos": X[:, :nq], "qvel": X[:, nq:], "qfrc_constraint": cf})


def run_linearised(spec: LinearisedSpec, tree, tree_meta: dict, emit=print) -> dict:
    """Every certificate of the spec on the plant's linearisation, with W sampled; the JSON-ready report."""
    from treegen.linear_model import MujocoPlant, linearize

    plant, lin = spec.plant, spec.lin
    if tuple(tree.inputs) != plant.obs_names:
        raise TreegenError(f"the tree's inputs {list(tree.inputs)} are not {plant.id}'s observation "
                           f"{list(plant.obs_names)}")
    t0 = time.monotonic()
    mj = MujocoPlant.of_plant(plant)
    model = Plant(linearize(eps=spec.eps, mj=mj), mj)
    sm = stand_in(lin)

    def stand_in_act(X):
        return tree.predict(np.atleast_2d(X) @ sm.M.T + sm.o)

    def plant_act(X):
        return tree.predict(_observe(plant, mj, np.atleast_2d(X)))

    model.plant_act = plant_act
    ctrl = Controller(plant.id, tree_pieces(tree, sm), stand_in_act, len(tree.leaves),
                      f"decision tree, {len(tree.leaves)} leaves, on the stand-in observation ({lin.note})")
    results = []
    for k, cert in enumerate(spec.certificates):
        rng = np.random.default_rng([spec.seed, k])
        cpu0 = time.process_time()
        res = _invariant(ctrl, model, spec, cert, rng)
        res["cpu_seconds"] = time.process_time() - cpu0
        res["expect"] = cert.expect
        res["rests_on"] = RESTS_ON
        res["ok"] = cert.expect in ("any", res["outcome"])
        results.append(res)
        emit(summary_line(res))
    lin_doc = model.linear.to_dict()
    lin_doc["state"] = list(lin.state_names)
    lin_doc["id"] = plant.id
    lin_doc["stand_in"] = lin.note
    return {"format": "treegen.certify", "version": 1, "spec": str(spec.path), "plant": lin_doc,
            "description": spec.description, "seed": spec.seed, "controller": tree_meta, "w": SAMPLED_W,
            "certificates": results, "seconds": time.monotonic() - t0}


def summary_line(res: dict) -> str:
    exp = "" if res["ok"] else f"  [EXPECTED {res['expect'].upper()}]"
    f = res.get("falsification")
    fs = (f"; falsification: {f['evaluations']} MuJoCo runs, worst score {f['worst_case']['score']:.3g}, "
          f"{f['failures']} failures" if f else "")
    return (f"{res['name']}: {res['outcome']} - {res['set_summary']}, {res['seconds']:.2f} s ({res['cpu_seconds']:.2f}"
            f" s CPU){fs} [{SAMPLED_W}]{exp}")


def _invariant(ctrl: Controller, model: Plant, spec: LinearisedSpec, cert: LinearisedCertificate, rng) -> dict:
    """The largest scale of the rest leaf's own Lyapunov ellipsoid (on a log grid from the smallest one holding the
    `contains` box up to the largest inside `within`) proved invariant leaf by leaf under the sampled W."""
    t0 = time.monotonic()
    names = list(spec.lin.state_names)
    box = {n: [float(a), float(b)] for n, a, b in zip(names, *cert.contains)}
    base = {"name": cert.name, "kind": "invariant", "description": cert.description, "contains": box,
            "disturbance": {"status": f"estimated by sampling ({SAMPLED_W})", "safety_factor": spec.safety_factor}}
    rest = controller_fixed_point(ctrl, model)
    if rest is None:
        return {**base, "outcome": "unknown", "verdict": "unknown (no affine piece holds its own fixed point)",
                "set": None, "set_summary": "none", "seconds": time.monotonic() - t0, "falsification": None,
                "proved": "nothing"}
    P = contractive_P(model.A + np.outer(model.B, rest[1].k), cert.q, cert.rate)
    E = Ellipsoid(rest[0], P, 1.0)
    r_lo, r_hi = containing_r(E, *cert.contains), limits_r(E, box_limits(*cert.within))
    trace, best = [], None
    for r in (np.geomspace(r_lo, r_hi, cert.scale_grid) if r_hi > r_lo else [r_lo]):
        Er = E.scaled(float(r))
        est = estimate_errors(model, ctrl.act, Er.sample, Er.to_state, spec.samples, spec.refine_evaluations,
                              spec.safety_factor, rng, P=P)
        verdict, info = check_scale(ctrl, Er, model, est.pnorm, rng, cert.search_samples, np.inf)
        trace.append({"r": float(r), "verdict": verdict, "disturbance_P_norm": est.pnorm})
        if verdict != "proved":
            break
        best = (Er, est, info)
    if best is None:
        outcome = "refuted" if trace[-1]["verdict"] == "refuted" else "unknown"
        return {**base, "outcome": outcome, "verdict": trace[-1]["verdict"] + " (against the sampled W)",
                "set": E.scaled(r_lo).to_dict(names), "set_summary": f"no scale holding the box ({trace[-1]['verdict']})",
                "scales": trace, "seconds": time.monotonic() - t0, "falsification": None, "proved": "nothing"}
    Es, est, info = best
    fal = None
    if cert.falsify and spec.falsify_evaluations:
        fal = falsify(model, model.plant_act, lambda Z: Es.to_state(np.atleast_2d(Z) * Es.s), len(names), Es.gauge,
                      np.zeros(len(names)), spec.falsify_steps, spec.falsify_evaluations, spec.seed,
                      theta_limit=np.inf).to_dict()
    falsified = bool(fal and fal["failures"])
    hw = dict(zip(names, Es.half_widths()))
    return {**base, "outcome": "falsified" if falsified else "certified",
            "verdict": ("FALSIFIED by MuJoCo: the sampled W missed a residual" if falsified else
                        f"proved against the sampled W ({SAMPLED_W})"),
            "set": Es.to_dict(names), "scales": trace,
            "set_summary": f"ellipsoid r = {Es.r:.4g}, " + ", ".join(f"|{n}| <= {hw[n]:.3g}" for n in
                                                                    ("theta1", "theta2") if n in hw),
            "disturbance": {**base["disturbance"], "kind": "P-ball: sqrt(w' P w) <= bound", "bound": est.pnorm,
                            "linearisation_error": est.to_dict()},
            "pieces": [p.to_dict() for p in info["pieces"]],
            "proved": (f"if every residual w lies in the sampled W (sqrt(w' P w) <= {est.pnorm:.4g}), every trajectory "
                       f"of x+ = A x + B u(x) + c + w from the set stays in it forever, so from the `contains` box too "
                       f"({SAMPLED_W})"),
            "falsification": fal,
            "sample_trajectories": mujoco_samples(model.plant_act, model, *cert.contains, spec.falsify_steps, rng),
            "seconds": time.monotonic() - t0}
