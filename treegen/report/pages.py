"""The report's text pages (index.html, rules.txt): their data, the one number format, the template environments."""

from __future__ import annotations

import base64
import hashlib
import json
import math
from pathlib import Path

from treegen.errors import TreegenError
from treegen.resources import jinja_env

JSON_POLICY = {"sort_keys": True, "allow_nan": False, "separators": (",", ":")}


def format_number(v, digits: int | None = None) -> str:
    """The one way the report prints a number: exact (shortest round-trip) by default, else `digits` significant."""
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    v = float(v)
    if not math.isfinite(v):
        return "NaN" if math.isnan(v) else ("+inf" if v > 0 else "-inf")
    if digits is None:
        return repr(v)
    return f"{v:.{digits}g}"


def html_env():
    """Jinja2 with autoescape on: every value from a tree file or a report is escaped unless marked safe."""
    env = jinja_env().overlay(autoescape=True)
    env.filters = {**env.filters, "num": format_number}
    env.policies = {**env.policies, "json.dumps_kwargs": dict(JSON_POLICY)}  # tojson: HTML-safe, no NaN
    return env


def text_env():
    env = jinja_env().overlay()
    env.filters = {**env.filters, "num": format_number}
    return env


def feature_dict(tree, feature) -> dict:
    """A feature as data for the `formula` macro (templates/report/macros.j2)."""
    return {"name": feature.name, "bias": feature.bias,
            "terms": [{"input": tree.inputs[i], "coefficient": c} for i, c in feature.terms]}


def tree_facts(tree, source: str | None) -> dict:
    """What identifies the tree: its file, hash, shape, features and provenance."""
    missing_left = sum(1 for nd in tree.nodes if not nd.is_leaf and nd.missing_left)
    return {
        "source": source,
        "sha256": tree.sha256,
        "depth": tree.depth,
        "leaves": len(tree.leaves),
        "nodes": len(tree.nodes),
        "levels": len({nd.value for nd in tree.leaves if not nd.is_affine}),
        "affine_leaves": sum(nd.is_affine for nd in tree.leaves),
        "inputs": list(tree.inputs),
        "action": {"name": tree.action_name, "low": tree.action_low, "high": tree.action_high},
        "features": [feature_dict(tree, f) for f in tree.features],
        "missing_left": missing_left,
        "missing_right": len(tree.nodes) - len(tree.leaves) - missing_left,
        "provenance": [{"key": k, "value": v if isinstance(v, str) else compact_json(v)}
                       for k, v in sorted(tree.provenance.items())],
    }


def compact_json(v) -> str:
    return json.dumps(v, sort_keys=True, separators=(", ", ": "), allow_nan=True)


# the headline metrics first, in the order `treegen evaluate` prints them; any others follow as they come
METRIC_ORDER = ("success_rate", "mean_return", "max_abs_theta", "max_abs_theta_steady", "max_abs_x",
                "sign_switches_per_s", "sign_switches_per_s_deadband", "mse", "r2", "r2_visited", "depth", "leaves")
# the columns a property table shows first; hashes stay in the JSON below it
PROPERTY_ORDER = ("name", "kind", "expect", "verdict", "as_expected", "replays", "counterexample", "teacher",
                  "seconds", "description")


def _ordered(keys: list[str], first: tuple[str, ...]) -> list[str]:
    return [k for k in first if k in keys] + [k for k in keys if k not in first]


def metrics_table(metrics: dict) -> dict:
    """Rows of the teacher-against-tree table: every metric either side has, the headline ones first."""
    sides = [s for s in ("teacher", "tree") if isinstance(metrics.get(s), dict)]
    keys: list[str] = []
    for s in sides:
        keys += [k for k in metrics[s] if k not in keys]
    keys = _ordered(keys, METRIC_ORDER)
    return {"sides": sides, "rows": [{"metric": k, "values": [_cell(metrics[s].get(k)) for s in sides]} for k in keys]}


def _cell(v):
    if v is None or isinstance(v, (bool, int, float)):
        return format_number(v, 4) if isinstance(v, float) else format_number(v)
    return v if isinstance(v, str) else compact_json(v)


def load_json_object(path: Path | str, what: str) -> dict:
    """A JSON object from a file the user named; a mistake is a one-line TreegenError."""
    path = Path(path)
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise TreegenError(f"{path}: no such {what}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise TreegenError(f"{path}: cannot read the {what} ({e})") from None
    except json.JSONDecodeError as e:
        raise TreegenError(f"{path}: {what} is not JSON ({e.msg} at line {e.lineno})") from None
    if not isinstance(obj, dict):
        raise TreegenError(f"{path}: {what} must be a JSON object")
    return obj


def load_verify_report(path: Path | str) -> dict:
    """A `treegen verify --report` JSON file."""
    return load_json_object(path, "verification report")


def load_metrics(path: Path | str, tree_sha256: str) -> dict:
    """A `treegen evaluate --report` JSON file: {"teacher": {...}, "tree": {...}, "tree_sha256": ...}, for this tree."""
    obj = load_json_object(path, "metrics report")
    if not isinstance(obj.get("tree"), dict):
        raise TreegenError(f"{path}: field 'tree': expected the tree's metrics (a treegen evaluate --report file)")
    if obj.get("tree_sha256", tree_sha256) != tree_sha256:
        raise TreegenError(f"{path}: field 'tree_sha256': these metrics are of another tree ({obj['tree_sha256']})")
    return {side: obj[side] for side in ("teacher", "tree") if isinstance(obj.get(side), dict)}


CELL_LIMIT = 240  # characters of one summary cell; the whole report is on the page as JSON below the tables


def _summary_cell(v) -> str:
    if isinstance(v, dict) and isinstance(v.get("verdict"), str):
        return v["verdict"]  # a nested check (e.g. the teacher's) reads as its verdict
    text = _cell(v)
    return text if len(text) <= CELL_LIMIT else text[: CELL_LIMIT - 1] + "…"


def verify_view(report: dict | None, tree_sha256: str) -> dict | None:
    """A verification report laid out as tables, whatever its exact shape: scalars as rows, lists of objects as tables.

    A table keeps the columns that read as one cell: scalars, counterexamples, and nested checks with a verdict.
    """
    if report is None:
        return None
    scalars, tables = [], []
    for key, value in report.items():
        if isinstance(value, list) and value and all(isinstance(r, dict) for r in value):
            cols: list[str] = []
            for r in value:
                cols += [c for c, v in r.items() if c not in cols and _one_cell(c, v)]
            cols = _ordered([c for c in cols if all(_one_cell(c, r.get(c)) for r in value)
                             and not c.endswith("sha256")], PROPERTY_ORDER)
            tables.append({"name": key, "columns": cols,
                           "rows": [[_summary_cell(r[c]) if c in r else "" for c in cols] for r in value]})
        else:
            scalars.append({"key": key, "value": _summary_cell(value)})
    shas = {v for k, v in report.items() if k in ("tree_sha256", "sha256") and isinstance(v, str)}
    if isinstance(report.get("tree"), dict) and isinstance(report["tree"].get("sha256"), str):
        shas.add(report["tree"]["sha256"])
    return {"scalars": scalars, "tables": tables, "raw": json.dumps(report, indent=1, sort_keys=True),
            "sha_mismatch": bool(shas) and tree_sha256 not in shas}


def _one_cell(key: str, v) -> bool:
    if v is None or isinstance(v, (str, bool, int, float)):
        return True
    return key == "counterexample" or (isinstance(v, dict) and isinstance(v.get("verdict"), str))


def render_rules(tree, rules: list[dict], facts: dict) -> str:
    return text_env().get_template("report/rules.txt.j2").render(tree=facts, rules=rules,
                                                                  action=tree.action_name)


def csp_hash(text: str) -> str:
    """The Content-Security-Policy source that admits exactly this inline script or style."""
    return "'sha256-" + base64.b64encode(hashlib.sha256(text.encode()).digest()).decode() + "'"


def inline_asset(env, name: str) -> str:
    """A static script or style from templates/report, checked safe to inline."""
    text = env.get_template(f"report/{name}").render()
    if "</" in text:  # would end the inline element early
        raise AssertionError(f"templates/report/{name} must not contain '</'")
    return text


def render_index(**context) -> str:
    from markupsafe import Markup

    env = html_env()
    style = inline_asset(env, "index.css")
    return env.get_template("report/index.html.j2").render(style=Markup(style), style_hash=csp_hash(style), **context)
