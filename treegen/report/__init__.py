"""The report: plots, the rule listing, the live decision-path dashboard and a summary page, in one folder.

It reads the tree file and a traces dict of numpy arrays; it never imports scikit-learn or torch.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from treegen import tree as tree_mod
from treegen.errors import TreegenError
from treegen.report import dashboard, pages, plots, views
from treegen.report.traces import check_traces, metrics_from_traces, tree_states

REPORT_FORMAT = "treegen.report"
MANIFEST = "report.json"

__all__ = ["build_report", "run_report", "MANIFEST"]


def build_report(tree, traces: dict, out_dir, verify_report=None, metrics: dict | None = None,
                 source: str | None = None) -> Path:
    """Write the whole report into out_dir (replaced only if it is empty or an earlier report); returns index.html.

    tree: a Tree or a tree-file path. verify_report: a `treegen verify --report` dict or JSON path.
    metrics: {"teacher": {...}, "tree": {...}}; without it the table is computed from the traces.
    """
    if not isinstance(tree, tree_mod.Tree):
        source = source or str(tree)
        tree = tree_mod.load(tree)
    traces = check_traces(traces)
    _check_traces_match(tree, traces)
    if verify_report is not None and not isinstance(verify_report, dict):
        verify_report = pages.load_verify_report(verify_report)
    metrics_note = ("Metrics as measured by treegen.evaluate." if metrics is not None else
                    "Metrics computed from the report's own traces: "
                    f"{traces['tree_act'].shape[0]} closed-loop episodes of up to {traces['tree_act'].shape[1]} steps "
                    f"per policy, same seeds; fidelity on {len(traces['fidelity_tree'])} held-out states.")
    metrics = _jsonable(metrics if metrics is not None else metrics_from_traces(tree, traces))

    out_dir = Path(out_dir)
    _check_replaceable(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        os.chmod(work, 0o755)  # mkdtemp makes 0700; a report is meant to be shared
        _write(tree, traces, work, verify_report, metrics, metrics_note, source)
        _replace_dir(work, out_dir)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    return out_dir / "index.html"


def _write(tree, traces, work: Path, verify_report, metrics, metrics_note, source) -> None:
    gear = dashboard.plant_geometry()["gear"]
    figures = plots.draw_all(tree, traces, work, gear)
    facts = pages.tree_facts(tree, source)
    rules_text = pages.render_rules(tree, views.leaf_rules(tree), facts)
    (work / "rules.txt").write_text(rules_text, encoding="utf-8")
    (work / "dashboard.html").write_text(dashboard.render(tree, traces, source), encoding="utf-8")
    figure_rows = []
    for name, (png, svg) in figures.items():
        w, h = plots.SIZES[name]
        title, caption = plots.caption(name, tree)
        figure_rows.append({"name": name, "title": title, "caption": caption, "png": png.name, "svg": svg.name,
                            "width": int(round(w * plots.DPI)), "height": int(round(h * plots.DPI))})
    missing = []
    if "decision_boundary" not in figures:
        missing.append("No decision-boundary map: the tree does not read both theta and theta_dot.")
    if "learning_curve" not in figures:
        missing.append("No learning curve: the teacher's training log holds none.")
    index = pages.render_index(
        tree=facts, figures=figure_rows, missing_figures=missing, rules=rules_text,
        metrics=pages.metrics_table(metrics), metrics_note=metrics_note,
        verify=pages.verify_view(verify_report, tree.sha256))
    (work / "index.html").write_text(index, encoding="utf-8")
    files = sorted(p.name for p in work.iterdir()) + [MANIFEST]
    manifest = {"format": REPORT_FORMAT, "version": 1, "tree": {"source": source, "sha256": tree.sha256},
                "figures": {name: [p.name for p in paths] for name, paths in figures.items()},
                "files": sorted(files), "metrics": metrics, "verification": verify_report is not None}
    (work / MANIFEST).write_bytes(tree_mod.canonical_json(_jsonable(manifest)))


def _check_traces_match(tree, traces: dict) -> None:
    """Refuse traces made with another tree: the report would describe a controller that is not this file."""
    got = traces["fidelity_tree"]
    want = tree.predict(tree_states(tree, traces["fidelity_states"]))
    bad = np.flatnonzero(got != want)
    if len(bad):
        k = int(bad[0])
        raise TreegenError(f"traces['fidelity_tree'][{k}] = {got[k]!r} but this tree gives {want[k]!r}: "
                           "the traces were not made with this tree")


def _jsonable(v):
    """Plain JSON values: numpy scalars and arrays unwrapped, NaN and infinities as null."""
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _check_replaceable(out_dir: Path) -> None:
    if not out_dir.exists():
        return
    if not out_dir.is_dir():
        raise TreegenError(f"{out_dir}: exists and is not a folder")
    if any(out_dir.iterdir()) and not _is_report(out_dir):
        raise TreegenError(f"{out_dir}: exists and is not a treegen report folder; choose another --out")


def _is_report(folder: Path) -> bool:
    try:
        return json.loads((folder / MANIFEST).read_text()).get("format") == REPORT_FORMAT
    except (OSError, ValueError, AttributeError):
        return False


def _replace_dir(new: Path, out_dir: Path) -> None:
    """Put the finished folder in place; an earlier report is moved aside first and removed after."""
    old = None
    if out_dir.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.old.", dir=out_dir.parent))
        os.replace(out_dir, old / out_dir.name)
    os.replace(new, out_dir)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def run_report(args, collect=None) -> int:
    """The `treegen report` command: args from cli.py; collect(tree) gives the traces (the CLI owns the teacher)."""
    source = str(args.tree)
    tree = tree_mod.load(args.tree)
    verify_report = pages.load_verify_report(args.verify_report) if args.verify_report else None
    metrics = None
    if getattr(args, "metrics", None):
        metrics = pages.load_metrics(args.metrics, tree.sha256)
    if collect is None:
        raise TreegenError("the report needs traces: no way to collect them was given")
    _check_replaceable(Path(args.out))  # before the rollouts, which take a while
    index = build_report(tree, collect(tree), args.out, verify_report=verify_report, metrics=metrics, source=source)
    print(index)
    return 0
