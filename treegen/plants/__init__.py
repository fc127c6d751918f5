"""Plants as data: a registry of `Plant` values, found by id as Gymnasium finds an EnvSpec.

Each registered plant lives in its own small module of this package; `get(id)` returns the value, `ids()` lists
them. A plant flows through the stages as an argument: no stage imports a plant's constants.
"""

from __future__ import annotations

import importlib

from treegen.errors import TreegenError
from treegen.plants.base import (ActionSpace, Anchor, Feature, MujocoSteps, PerturbationAxis, Plant, Signal,
                                 box_action, discrete_action)

__all__ = ["ActionSpace", "Anchor", "Feature", "MujocoSteps", "PerturbationAxis", "Plant", "Signal", "box_action",
           "discrete_action", "DEFAULT_PLANT", "get", "ids", "registered", "register", "resolve", "check_same",
           "check_tree_actions", "tree_actions"]

DEFAULT_PLANT = "InvertedPendulum-v5"

# id -> module of this package holding PLANT; imported on first use so `treegen plants` stays fast
_MODULES = {
    "InvertedPendulum-v5": "inverted_pendulum",
    "InvertedDoublePendulum-v5": "inverted_double_pendulum",
    "Pendulum-v1": "pendulum",
    "MountainCarContinuous-v0": "mountain_car",
    "CartPole-v1": "cartpole",
    "Acrobot-v1": "acrobot",
    "LunarLanderContinuous-v3": "lunar_lander",
    "Swimmer-v5": "swimmer",
    "Hopper-v5": "hopper",
}
_EXTRA: dict[str, Plant] = {}


def ids() -> list[str]:
    """Every registered plant id, built-in ones first in registry order."""
    return list(_MODULES) + [k for k in _EXTRA if k not in _MODULES]


def get(plant_id: str) -> Plant:
    """The registered plant named plant_id; an unknown id is a TreegenError listing the known ones."""
    if isinstance(plant_id, Plant):
        return plant_id
    if plant_id in _EXTRA:
        return _EXTRA[plant_id]
    module = _MODULES.get(plant_id)
    if module is None:
        raise TreegenError(f"unknown plant {plant_id!r}; `treegen plants` lists the registered ones "
                           f"({', '.join(ids())}), or give a plant TOML file")
    return importlib.import_module(f"treegen.plants.{module}").PLANT


def registered() -> list[Plant]:
    """Every registered plant, in `ids()` order."""
    return [get(i) for i in ids()]


def register(plant: Plant) -> Plant:
    """Add a user's plant (from a TOML file or a factory) to this process's registry; an id clash is an error."""
    if plant.id in _MODULES or (plant.id in _EXTRA and _EXTRA[plant.id] != plant):
        raise TreegenError(f"plant id {plant.id!r} is already registered; give the plant another id")
    _EXTRA[plant.id] = plant
    return plant


def resolve(text) -> Plant:
    """A plant from what a user typed: a registered id, a plant TOML file (*.toml), or module:factory; the plant is
    registered in this process, so a tree file naming its id finds it again."""
    if isinstance(text, Plant):
        return text
    text = str(text)
    if text in _MODULES or text in _EXTRA:
        return get(text)
    from treegen.plants import user

    if text.endswith(".toml"):
        return register(user.from_toml(text))
    if ":" in text and not text.startswith(":"):
        return register(user.from_factory(text))
    return get(text)


def check_same(named: str, plant: Plant | None, source) -> Plant:
    """The plant a file names (a tree file, a teacher), checked against --plant when given: one plant or an error."""
    if plant is not None and plant.id != named:
        raise TreegenError(f"{source}: made for plant {named}, but --plant is {plant.id}")
    return plant if plant is not None else get(named)


def check_tree_actions(tree, source: str = "tree file") -> None:
    """A tree that names a registered plant (its `plant` field, or provenance.plant) and reads its observation must
    act in that plant's action space: as many outputs, or a class tree with the same labels; a TreegenError
    naming both otherwise."""
    plant_id = getattr(tree, "plant", None)
    if plant_id in (None, DEFAULT_PLANT):  # the default is not a statement; an older file may name it in provenance
        plant_id = (tree.provenance or {}).get("plant", plant_id)
    if not isinstance(plant_id, str) or plant_id not in ids() or tuple(tree.inputs) != get(plant_id).obs_names:
        return  # no plant, or one whose observation the tree does not read (a default, not a statement)
    space = get(plant_id).action
    if space.is_discrete != tree.is_discrete:
        raise TreegenError(f"{source}: the tree {'answers a class' if tree.is_discrete else 'has continuous outputs'}"
                           f", but its plant {plant_id} acts with {space.describe()}")
    if space.is_discrete and tuple(tree.labels) != space.labels:
        raise TreegenError(f"{source}: the tree's classes {list(tree.labels)} differ from its plant {plant_id}'s "
                           f"{list(space.labels)}")
    if not space.is_discrete and tree.n_outputs != space.outputs:
        raise TreegenError(f"{source}: the tree has {tree.n_outputs} outputs "
                           f"{[a.name for a in tree.actions]}, but its plant {plant_id} acts with {space.outputs}: "
                           f"{space.describe()}")


def tree_actions(space: ActionSpace) -> tuple:
    """A plant's action space as the tree file's actions: one per box output, or the one discrete action."""
    from treegen.tree import Action

    if space.is_discrete:
        return (Action(space.names[0], space.units[0] if space.units else "", labels=space.labels),)
    return tuple(Action(n, u, lo, hi) for n, u, lo, hi in zip(space.names, space.units, space.low, space.high))
