"""A user's own plant: a registered Gymnasium id plus a small TOML file of names, units and bounds, or module:factory."""

from __future__ import annotations

import importlib
import math
from pathlib import Path

from treegen.errors import TreegenError
from treegen.plants.base import Plant, Signal, box_action, discrete_action
from treegen.plants.dynamics import NONE, Certify

TOML_FIELDS = ("id", "env_id", "control_period", "episode_steps", "observation", "action")


def _need(doc: dict, key: str, kind, where: str, source):
    if key not in doc:
        raise TreegenError(f"{source}: field '{where}{key}': missing")
    v = doc[key]
    if kind is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise TreegenError(f"{source}: field '{where}{key}': expected a finite number, got {v!r}")
        return float(v)
    if kind is int and (isinstance(v, bool) or not isinstance(v, int)):
        raise TreegenError(f"{source}: field '{where}{key}': expected a whole number, got {v!r}")
    if not isinstance(v, kind):
        raise TreegenError(f"{source}: field '{where}{key}': expected {kind.__name__}, got {type(v).__name__}")
    return v


def from_toml(path: Path | str) -> Plant:
    """The plant a TOML file states; a missing or inconsistent field is a TreegenError naming it.

    id, env_id (a registered Gymnasium id), control_period, episode_steps, [[observation]] tables (name, unit, low,
    high) and [action] (kind "box" with names, units, low, high lists; or "discrete" with name and labels);
    optional: reward_threshold, reset_low/reset_high (default: the observation's ranges), env_kwargs, plot_signals,
    failure (text), packages, and [certify] kind = "none" with its reason (equations and linearisations are code:
    a module:factory plant states them).
    """
    from treegen.resources import read_toml

    doc = read_toml(path, "plant file")
    unknown = sorted(set(doc) - set(TOML_FIELDS) - {"reward_threshold", "reset_low", "reset_high", "env_kwargs",
                                                    "plot_signals", "failure", "packages", "description", "certify"})
    if unknown:
        raise TreegenError(f"{path}: field '{unknown[0]}': unknown (known: {', '.join(TOML_FIELDS)}, reward_threshold, "
                           f"reset_low, reset_high, env_kwargs, plot_signals, failure, packages, certify)")
    pid, env_id = _need(doc, "id", str, "", path), _need(doc, "env_id", str, "", path)
    period = _need(doc, "control_period", float, "", path)
    steps = _need(doc, "episode_steps", int, "", path)
    if period <= 0 or steps < 1:
        raise TreegenError(f"{path}: field '{'control_period' if period <= 0 else 'episode_steps'}': must be > 0")
    signals = []
    for i, o in enumerate(_need(doc, "observation", list, "", path)):
        w = f"observation[{i}]."
        if not isinstance(o, dict):
            raise TreegenError(f"{path}: field 'observation[{i}]': expected a table")
        extra = sorted(set(o) - {"name", "unit", "low", "high", "description"})
        if extra:
            raise TreegenError(f"{path}: field '{w}{extra[0]}': unknown (known: name, unit, low, high, description)")
        name = _need(o, "name", str, w, path)
        if not name.isidentifier():
            raise TreegenError(f"{path}: field '{w}name': {name!r} is not an identifier")
        lo, hi = _need(o, "low", float, w, path), _need(o, "high", float, w, path)
        if not lo < hi:
            raise TreegenError(f"{path}: field '{w}low': {lo} must be below high {hi}")
        signals.append(Signal(name, str(o.get("unit", "")), lo, hi, str(o.get("description", ""))))
    if not signals:
        raise TreegenError(f"{path}: field 'observation': name at least one entry")
    names = [s.name for s in signals]
    if len(set(names)) != len(names):
        raise TreegenError(f"{path}: field 'observation': names must be distinct, got {names}")
    act = _need(doc, "action", dict, "", path)
    extra = sorted(set(act) - {"kind", "name", "labels", "names", "units", "low", "high"})
    if extra:
        raise TreegenError(f"{path}: field 'action.{extra[0]}': unknown (known: kind, names, units, low, high; "
                           f"discrete: name, labels)")
    kind = act.get("kind", "box")
    try:
        if kind == "discrete":
            action = discrete_action(_need(act, "name", str, "action.", path),
                                     *[str(v) for v in _need(act, "labels", list, "action.", path)])
        elif kind == "box":
            lists = [_need(act, k, list, "action.", path) for k in ("names", "units", "low", "high")]
            if len({len(v) for v in lists}) != 1:
                raise TreegenError(f"{path}: field 'action': names, units, low and high need one entry per output, "
                                   f"got {[len(v) for v in lists]}")
            action = box_action(*zip(*lists))
        else:
            raise TreegenError(f"{path}: field 'action.kind': {kind!r}, choose box or discrete")
    except (ValueError, TypeError) as e:
        raise TreegenError(f"{path}: field 'action': {e}") from None
    reset = []
    for key, default in (("reset_low", [s.low for s in signals]), ("reset_high", [s.high for s in signals])):
        v = doc.get(key, default)
        if not isinstance(v, list) or len(v) != len(signals) or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v):
            raise TreegenError(f"{path}: field '{key}': expected {len(signals)} finite numbers, one per observation")
        reset.append(tuple(float(x) for x in v))
    kwargs = doc.get("env_kwargs", {})
    if not isinstance(kwargs, dict):
        raise TreegenError(f"{path}: field 'env_kwargs': expected a table")
    threshold = doc.get("reward_threshold")
    if threshold is not None:
        threshold = _need(doc, "reward_threshold", float, "", path)
    certify = _certify(doc, path)
    try:
        return Plant(id=pid, env_id=env_id, engine="gymnasium", observation=tuple(signals), action=action,
                     control_period=period, episode_steps=steps, reward_threshold=threshold, reset_low=reset[0],
                     reset_high=reset[1], failure=str(doc.get("failure", "as the environment terminates")),
                     env_kwargs=tuple(sorted(kwargs.items())), plot_signals=tuple(doc.get("plot_signals", ())),
                     packages=tuple(doc.get("packages", ())), source=str(path), certify=certify)
    except ValueError as e:
        raise TreegenError(f"{path}: {e}") from None


def _certify(doc: dict, path) -> Certify | None:
    """The plant file's [certify] table: kind "none" and why no certificate can rest on the plant (None if absent)."""
    if "certify" not in doc:
        return None
    table = _need(doc, "certify", dict, "", path)
    extra = sorted(set(table) - {"kind", "reason"})
    if extra:
        raise TreegenError(f"{path}: field 'certify.{extra[0]}': unknown (known: kind, reason)")
    kind = _need(table, "kind", str, "certify.", path)
    if kind != NONE:
        raise TreegenError(f"{path}: field 'certify.kind': {kind!r}: a plant file can only say \"none\" (equations "
                           f"and a linearisation are code: give the plant as module:factory with Plant.certify)")
    reason = _need(table, "reason", str, "certify.", path).strip()
    if not reason:
        raise TreegenError(f"{path}: field 'certify.reason': say why no certificate can rest on the plant")
    return Certify(NONE, reason=reason)


def from_factory(text: str) -> Plant:
    """module:factory: import the module (which may register its own Gymnasium env) and call factory() -> Plant."""
    module, _, name = text.partition(":")
    try:
        mod = importlib.import_module(module)
    except ImportError as e:
        raise TreegenError(f"--plant {text}: cannot import {module} ({e})") from None
    factory = getattr(mod, name, None)
    if not callable(factory):
        raise TreegenError(f"--plant {text}: {module} has no callable {name!r}")
    plant = factory()
    if not isinstance(plant, Plant):
        raise TreegenError(f"--plant {text}: {name}() returned {type(plant).__name__}, not a treegen.plants.Plant")
    return plant
