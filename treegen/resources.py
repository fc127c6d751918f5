"""Where the package's data lives (templates, specs, the shipped teacher), in a checkout and an installed wheel alike.

In a checkout, templates/ and verify/ sit beside the package; in a wheel they are the packages treegen.templates
and treegen.specs (pyproject.toml maps them). Nothing here looks in the working folder.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from treegen.errors import TreegenError

PACKAGE = Path(__file__).resolve().parent
SHIPPED_TEACHER = PACKAGE / "data" / "teacher"  # InvertedPendulum-v5's
SHIPPED_TEACHERS = PACKAGE / "data" / "teachers"  # one folder per other plant id: data/teachers/<plant id>/
# InvertedPendulum-v5's learned smooth teacher: a linear law trained by ARS in perturbed episodes (pipeline --oracle ars)
ARS_TEACHER = SHIPPED_TEACHERS / "InvertedPendulum-v5-ars"
TEACHER_META = "teacher.json"
TEACHER_META_MAX_BYTES = 4 << 20
TEACHER_WEIGHTS_MAX_BYTES = 512 << 20
MAX_HIDDEN = 4096  # units per layer: 4096^2 float32 is 64 MiB, far above any pendulum policy


def _data_dir(checkout_name: str, installed_name: str) -> Path:
    """checkout_name beside the package in a source checkout, else the package's own installed_name folder."""
    checkout = PACKAGE.parent / checkout_name
    if checkout.is_dir() and (PACKAGE.parent / "pyproject.toml").is_file():
        return checkout
    return PACKAGE / installed_name


def templates_dir() -> Path:
    """The templates/ folder: beside the package in a checkout, or treegen/templates in a wheel."""
    return _data_dir("templates", "templates")


def specs_dir() -> Path:
    """The property specs: verify/ in a checkout, treegen/specs in a wheel."""
    return _data_dir("verify", "specs")


def spec_file(name: str = "default.toml") -> Path:
    """One shipped spec file by name; a TreegenError if this installation lacks it."""
    path = specs_dir() / name
    if not path.is_file():
        raise TreegenError(f"the shipped spec {name!r} is missing from {path.parent} (a broken installation)")
    return path


SPEC_MAX_BYTES = 4 << 20


def read_toml(path: Path | str, what: str = "spec file") -> dict:
    """A TOML file (a verify or certify spec) as a dict, read as a capped regular file; any problem is one TreegenError."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python < 3.11
        import tomli as tomllib
    from treegen.jsonio import read_regular_file  # the one capped reader, its errors already TreegenErrors

    path = Path(path)
    raw = read_regular_file(path, what, SPEC_MAX_BYTES)
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise TreegenError(f"{path}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as e:
        raise TreegenError(f"{path}: not valid TOML ({e})") from None


def jinja_env():
    """The one Jinja2 environment every exporter and the report render with: strict, no autoescape surprises."""
    import jinja2

    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(templates_dir())),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
        autoescape=False,
    )


def repo_file(relative: str) -> Path:
    """A file of the source checkout (generated/, docs/); a TreegenError outside a checkout, never the cwd."""
    path = PACKAGE.parent / relative
    if not ((PACKAGE.parent / "pyproject.toml").is_file() and path.exists()):
        raise TreegenError(f"{relative}: only in a treegen source checkout, and this installation is not one")
    return path


def shipped_teacher(plant_id: str | None = None) -> Path:
    """The teacher treegen ships for a plant (None: InvertedPendulum-v5); a TreegenError if it ships none."""
    from treegen.plants import DEFAULT_PLANT

    if plant_id is None or plant_id == DEFAULT_PLANT:  # its teacher ships where it did before there were plants
        return SHIPPED_TEACHER
    folder = SHIPPED_TEACHERS / plant_id
    if not (folder / TEACHER_META).is_file():
        raise TreegenError(f"plant {plant_id}: treegen ships no teacher for it; train one (`treegen teacher train "
                           f"--plant {plant_id} --out DIR`) and give --teacher DIR")
    return folder


def teacher_meta(folder: Path) -> dict:
    """A teacher folder's teacher.json as a dict, read with a cap; any problem is one TreegenError."""
    from treegen.jsonio import read_regular_file

    meta_path = Path(folder) / TEACHER_META
    raw = read_regular_file(meta_path, "teacher metadata file", TEACHER_META_MAX_BYTES)
    try:
        meta = json.loads(raw)
    except ValueError as e:
        raise TreegenError(f"{meta_path}: not JSON ({e})") from None
    if not isinstance(meta, dict):
        raise TreegenError(f"{meta_path}: expected a JSON object")
    return meta


def teacher_dir(path: Path | str | None, plant_id: str | None = None) -> Path:
    """A teacher folder checked before any weights load: a folder holding a sane teacher.json (default: the one
    shipped for plant_id); with plant_id, a teacher made for another plant is refused."""
    folder = Path(path) if path is not None else shipped_teacher(plant_id)
    what = f"--teacher {folder}"
    if not folder.exists():
        raise TreegenError(f"{what}: no such folder")
    if not folder.is_dir():
        raise TreegenError(f"{what}: is a file; give the folder that holds {TEACHER_META}")
    meta_path = folder / TEACHER_META
    if not meta_path.exists():
        raise TreegenError(f"{what}: no teacher here ({TEACHER_META} missing)")
    from treegen import plants

    meta = teacher_meta(folder)
    named = meta.get("plant", plants.DEFAULT_PLANT)
    if plant_id is not None and named != plant_id:
        raise TreegenError(f"{meta_path}: the teacher was trained on plant {named}, not {plant_id}")
    if "env_id" in meta:
        # a built-in plant's env id is known; a user's plant (a TOML file, a factory) may spell its own
        env_id = plants.get(named).env_id if named in plants.ids() and plants.get(named).source == "builtin" else None
        if env_id is not None and meta["env_id"] != env_id:
            raise TreegenError(f"{meta_path}: field 'env_id': {meta['env_id']!r} is not plant {named}'s {env_id!r}")
    kind = meta.get("kind", "td3")
    if kind == "lqr":  # its law is read and checked whole here: cheap, and before any progress line
        from treegen.lqr import read_law

        read_law(meta, meta_path)
    if kind == "td3":
        hidden = (meta.get("config") or {}).get("hidden") if isinstance(meta.get("config"), dict) else None
        if isinstance(hidden, bool) or not isinstance(hidden, int) or not 1 <= hidden <= MAX_HIDDEN:
            raise TreegenError(f"{meta_path}: field 'config.hidden': expected a whole number in [1, {MAX_HIDDEN}], "
                               f"got {hidden!r}")
    weights = {"td3": ("actor.pt", "critic.pt"), "sb3": ("actor.pt", "critic.pt"), "mlp": ("actor.pt",),
               "onnx": ("model.onnx",)}.get(kind, ()) if isinstance(kind, str) else ()
    for name in weights:
        w = folder / name
        if w.exists() and not w.is_file():
            raise TreegenError(f"{w}: is not a regular file")
        if w.is_file() and w.stat().st_size > TEACHER_WEIGHTS_MAX_BYTES:
            raise TreegenError(f"{w}: {w.stat().st_size} bytes is larger than the "
                               f"{TEACHER_WEIGHTS_MAX_BYTES}-byte limit for teacher weights")
    act = meta.get("action")
    if isinstance(act, dict) and act.get("kind") != "discrete":  # a box: one finite low < high per output
        lo, hi = act.get("low"), act.get("high")
        lo, hi = (lo, hi) if isinstance(lo, list) and isinstance(hi, list) else ([lo], [hi])
        if not lo or len(lo) != len(hi) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in lo + hi) or \
                not all(a < b for a, b in zip(lo, hi)):
            raise TreegenError(f"{meta_path}: field 'action': expected finite low < high, got {act!r}")
    return folder
