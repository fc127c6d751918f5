"""A certificate drawn over the phase portrait: proved, refuted and unknown start boxes, the goal and the invariant
set, and sample trajectories, from a `treegen certify` report alone (no plant, no tree needed).

A 2-D plant (Pendulum, MountainCar) is drawn as it is; a higher-dimensional one as the projection onto two named
state axes (PHASE_AXES), which the title says."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import rc_context
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse, Polygon, Rectangle

from treegen.report import plots

COLOURS = {"proved": "#2ca02c", "refuted": "#d62728", "unknown": "#bbbbbb", "goal": "#1f77b4",
           "invariant": "#9467bd", "trajectory": "#ff7f0e", "tube": "#8c564b"}
# the pole's phase plane where the state has one; otherwise the first two state axes
PHASE_AXES = (("theta", "theta_dot"), ("theta1", "theta1_dot"), ("theta", "omega"))
SAMPLED_W = "sampled W, not proved"
SIZE = (8.0, 5.5)  # inches
OUTCOME_VERDICT = {"certified": "proved", "refuted": "refuted", "falsified": "refuted", "unknown": "unknown"}


def state_names(report: dict) -> list[str]:
    """The certified state's axes: an analytic plant's dynamics, or the MuJoCo linear model's state."""
    if "dynamics" in report:
        return list(report["dynamics"]["state"])
    return list(report["plant"]["state"])


def phase_axes(names: list[str]) -> tuple[str, str]:
    for a, b in PHASE_AXES:
        if a in names and b in names:
            return a, b
    return names[0], names[1]


def rests_on_sampled_w(cert: dict) -> bool:
    """Whether a certificate rests on a disturbance set W estimated by sampling (then nothing about W is proved)."""
    return SAMPLED_W in str(cert.get("rests_on", "")) or \
        "estimated by sampling" in str((cert.get("disturbance") or {}).get("status", ""))


def sampled_w(report: dict) -> bool:
    return any(rests_on_sampled_w(c) for c in report["certificates"])


def figure_names(report: dict) -> list[str]:
    """One figure per reach-avoid certificate of an analytic plant; one of all certificates on a MuJoCo plant."""
    if "dynamics" in report:
        names = [c["name"] for c in report["certificates"] if c["kind"] == "reach-avoid"]
        return names or [c["name"] for c in report["certificates"] if (c.get("set") or {}).get("P")][:1]
    return ["certificates"] if any(_ellipsoid(c) or c["kind"] == "reach" for c in report["certificates"]) else []


def _ellipsoid(cert: dict) -> dict | None:
    s = cert.get("set") or {}
    return s if s.get("P") is not None and s.get("center") is not None else None


def _rect(ax, box: dict, dims, colour, alpha, flat: float, label=None, fill=True, ls="-"):
    (x0, x1), (y0, y1) = box[dims[0]], box[dims[1]]
    if y1 - y0 <= 0:  # a start set with a fixed coordinate: a thin band, so it shows
        y0, y1 = y0 - flat, y1 + flat
    if x1 - x0 <= 0:
        x0, x1 = x0 - flat, x1 + flat
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor=colour if fill else "none", edgecolor=colour,
                           alpha=alpha, lw=0.4 if fill else 1.2, label=label, ls=ls))


def _invariant(ax, s: dict, names, dims, label):
    """An invariant set: a Riccati ellipsoid, or a sliding set (|T x| <= half) drawn as its exact shadow, the hull of
    its vertices' projections."""
    if "P" in s:
        _ellipse(ax, s["center"], s["P"], s["r"], names, dims, label, s.get("centers"))
        return
    from scipy.spatial import ConvexHull

    i, j = names.index(dims[0]), names.index(dims[1])
    half = np.array(s["half"])
    signs = np.array(np.meshgrid(*[[-1.0, 1.0]] * len(half), indexing="ij")).reshape(len(half), -1).T
    V = (signs * half) @ np.linalg.inv(np.array(s["T"])).T
    pts = V[:, [i, j]]
    ax.add_patch(Polygon(pts[ConvexHull(pts).vertices], facecolor="none", edgecolor=COLOURS["invariant"], lw=1.5,
                         label=label))


def _ellipse(ax, center, P, r, names, dims, label=None, centers=None):
    """The shadow of {(x - c)' P (x - c) <= r} on the two axes: the 2x2 block of r P^-1 (exact in 2-D)."""
    i, j = names.index(dims[0]), names.index(dims[1])
    S = (np.linalg.inv(np.array(P, dtype=np.float64)) * float(r))[np.ix_([i, j], [i, j])]
    w, V = np.linalg.eigh(S)
    for k, c in enumerate(centers or [center]):
        ax.add_patch(Ellipse((c[i], c[j]), 2 * np.sqrt(w[1]), 2 * np.sqrt(w[0]),
                             angle=float(np.degrees(np.arctan2(V[1, 1], V[0, 1]))), facecolor="none",
                             edgecolor=COLOURS["invariant"], lw=1.2, label=label if k == 0 else None))


def _trajectories(ax, trajs, names, dims, label):
    for k, traj in enumerate(trajs):
        T = np.array(traj, dtype=np.float64)
        ax.plot(T[:, names.index(dims[0])], T[:, names.index(dims[1])], color=COLOURS["trajectory"], lw=0.8,
                alpha=0.8, label=label if k == 0 else None)


def _legend(ax, fractions: dict | None):
    handles = [Rectangle((0, 0), 1, 1, color=COLOURS[k], alpha=0.7) for k in ("proved", "refuted", "unknown")]
    labels = ([f"{k} {100 * fractions[k]:.4g}% of the start set" for k in ("proved", "refuted", "unknown")]
              if fractions else ["proved (certified) start box", "refuted start box", "unknown start box"])
    h2, l2 = ax.get_legend_handles_labels()
    ax.legend(handles + h2, labels + l2, loc="best", fontsize=8)


def _axes_note(names, dims) -> str:
    if len(names) == 2:
        return ""
    return f"projection onto ({dims[0]}, {dims[1]}) of the {len(names)}-d state"


def certificate_figure(report: dict, name: str | None = None, dims: tuple[str, str] | None = None) -> Figure:
    """The figure `name` of figure_names(report) (the first when None)."""
    names = state_names(report)
    dims = dims or phase_axes(names)
    available = figure_names(report)
    if name is None and available:
        name = available[0]
    if name not in available:
        raise ValueError(f"the report has no drawable certificate {name or ''!r}".replace(" ''", ""))
    fig = Figure(figsize=SIZE, dpi=plots.DPI, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    if "dynamics" in report:
        title = _draw_plant_certificate(ax, report, name, names, dims)
    else:
        title = _draw_mujoco_certificates(ax, report, names, dims)
    ax.autoscale_view()
    ax.set_xlabel(dims[0])
    ax.set_ylabel(dims[1])
    from treegen.plants import DEFAULT_PLANT  # the MuJoCo cart-pole's reports name no plant id

    plant = report["plant"] if isinstance(report["plant"], str) else report["plant"].get("id", DEFAULT_PLANT)
    note = _axes_note(names, dims) + (f" [{SAMPLED_W}]" if sampled_w(report) else "")
    ax.set_title(f"{plant}: {title}" + (f"\n{note}" if note else ""), fontsize=9)
    return fig


def _draw_plant_certificate(ax, report, name, names, dims) -> str:
    cert = next(c for c in report["certificates"] if c["name"] == name)
    if cert["kind"] == "invariant":
        _invariant(ax, cert["set"], names, dims, "invariant set")
        return f"{cert['name']} ({cert['outcome']}, {_time(cert)})"
    start = cert["start"]
    flat = 0.01 * max(max(start[d][1] - start[d][0], 1e-9) for d in dims)
    for b in cert.get("proved_box_list", []):
        _rect(ax, b, dims, COLOURS["proved"], 0.5, flat)
    for b in cert.get("unknown_boxes", []):
        _rect(ax, b["box"], dims, COLOURS["unknown"], 0.8, flat)
    for b in cert.get("refuted_boxes", []):
        _rect(ax, b["box"], dims, COLOURS["refuted"], 0.8, flat)
    if cert.get("goal"):
        _rect(ax, cert["goal"], dims, COLOURS["goal"], 0.9, flat, "goal set", fill=False)
    inv = cert.get("joined_invariant_set")
    if inv:
        _invariant(ax, inv, names, dims, "joined invariant set")
    _trajectories(ax, cert.get("sample_trajectories", []), names, dims, "sample trajectories (the equations)")
    _legend(ax, cert["fractions"])
    return f"{cert['name']} ({cert['outcome']}, {_time(cert)})"


def _time(cert: dict) -> str:
    return f"{cert['seconds']:.1f} s, {cert['cpu_seconds']:.1f} s CPU"


def _draw_mujoco_certificates(ax, report, names, dims) -> str:
    """Every certificate at once: each invariant ellipsoid, each reach start box by outcome with its tube's extent."""
    flat = 1e-3
    for cert in report["certificates"]:
        E = _ellipsoid(cert)
        if E is not None and cert["kind"] == "invariant":
            _ellipse(ax, E["center"], E["P"], E["r"], names, dims,
                     f"invariant set {cert['name']!r} ({cert['outcome']})")
        box = cert.get("initial_box") or (cert.get("contains") if cert["kind"] == "invariant" else None)
        if box is not None:
            verdict = OUTCOME_VERDICT.get(cert.get("outcome"), "unknown")
            _rect(ax, box, dims, COLOURS[verdict], 0.55, flat)
        ext = (cert.get("set") or {}).get("extent") if cert["kind"] == "reach" else None
        if ext is not None:
            _rect(ax, ext, dims, COLOURS["tube"], 0.9, flat, None, fill=False, ls="--")
    _trajectories(ax, [t for c in report["certificates"] for t in c.get("sample_trajectories", [])], names, dims,
                  "sample trajectories (MuJoCo)")
    if any(c["kind"] == "reach" for c in report["certificates"]):
        ax.plot([], [], color=COLOURS["tube"], ls="--", lw=1.2, label="reach tube's extent")
    _legend(ax, None)
    done = sum(c["outcome"] == "certified" for c in report["certificates"])
    cpu = sum(c["cpu_seconds"] for c in report["certificates"])
    return f"{done} of {len(report['certificates'])} certificates certified ({report['seconds']:.1f} s, {cpu:.1f} s CPU)"


def save_certificate_figure(report: dict, out: Path, name: str | None = None) -> list[Path]:
    """PNG and SVG of the figure, reproducible (the report's own savefig settings: no dates, a fixed id salt)."""
    out = Path(out)
    with rc_context(plots.RC):
        fig = certificate_figure(report, name)
        return plots.save(fig, out.parent, out.name)
