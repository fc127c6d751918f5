"""The one output writer: an output set is built in a hidden sibling folder and swapped in whole.

A folder treegen writes carries a marker (MARKER) naming every entry it wrote. treegen replaces or removes only
what a marker names (or a single JSON file whose "format" is treegen's); anything else is refused before any work.
On Linux the swap is one renameat2(RENAME_EXCHANGE), so a reader sees the old set or the new one, never a mix;
elsewhere it is two renames and a reader may briefly see no folder, but still never a mix.
A process killed mid-write leaves only hidden `.NAME.treegen-*` siblings; the next write to NAME removes them.
"""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Callable

from treegen.errors import TreegenError

MARKER = ".treegen-output.json"
MARKER_FORMAT = "treegen.output"
MARKER_VERSION = 1
DISPOSABLE = {"__pycache__"}  # caches Python makes beside an exported module: rebuilt on import, nobody's data
TEMP_TAG = ".treegen-"  # hidden siblings: .NAME.treegen-new-PID-XXXX / .NAME.treegen-old-PID-XXXX
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _step(name: str) -> None:
    """A named point of the write protocol; tests replace this to inject a failure (or a kill) at each one."""


# --- checks made before the long work ----------------------------------------------------------------------------
def _absolute(path: Path | str, what: str) -> Path:
    """path made absolute without following links; the root, the working folder or a folder above it is refused."""
    given = Path(path)
    absolute = Path(os.path.abspath(given))
    if not absolute.name:
        raise TreegenError(f"{what} {given}: is the root folder")
    cwd = Path(os.path.abspath(os.getcwd()))
    if cwd == absolute or absolute in cwd.parents:
        raise TreegenError(f"{what} {given}: is the working folder or holds it; choose a folder inside it or elsewhere")
    return absolute


def check_folder(folder: Path | str, what: str = "--out") -> Path:
    """Refuse a target folder treegen may not write: a file, foreign contents, an unwritable parent. Returns it."""
    given = Path(folder)
    folder = _absolute(given, what)
    remove_stale_temps(folder)  # first, so a set a killed swap had moved aside is back in place
    if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
        raise TreegenError(f"{what} {given}: exists and is not a folder")
    if folder.is_dir():
        foreign = foreign_entries(folder)
        if foreign:
            raise TreegenError(f"{what} {given}: holds {_names(foreign)}, which treegen did not write; "
                               "choose another folder or move them away (treegen replaces only its own outputs)")
    _check_parent_writable(folder, given, what)
    return given


def check_file(path: Path | str, what: str = "--report") -> Path:
    """Refuse a target file treegen may not write: a folder, a file that is not a treegen JSON, an unwritable parent."""
    given = Path(path)
    path = _absolute(given, what)
    if path.is_symlink() or (path.exists() and not path.is_file()):
        raise TreegenError(f"{what} {given}: exists and is not a regular file")
    if path.is_file() and not is_treegen_json(path):
        raise TreegenError(f"{what} {given}: exists and is not a JSON file treegen wrote; choose another path")
    _check_parent_writable(path, given, what)
    return given


def _check_parent_writable(path: Path, given: Path, what: str) -> None:
    """Create the missing parents and prove the parent takes a new entry (a temp folder made and removed)."""
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        probe = tempfile.mkdtemp(prefix=f".{path.name}{TEMP_TAG}probe-", dir=parent)
        os.rmdir(probe)
    except (FileExistsError, NotADirectoryError):
        raise TreegenError(f"{what} {given}: a parent folder is a file") from None
    except OSError as e:
        raise TreegenError(f"{what} {given}: cannot write there ({e.strerror or e})") from None


def _names(paths) -> str:
    names = sorted(p.name for p in paths)
    return ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")


# --- ownership ----------------------------------------------------------------------------------------------------
def owned_entries(folder: Path) -> set[str] | None:
    """The entry names the folder's marker says treegen wrote; None if the folder carries no valid marker."""
    try:
        m = json.loads((folder / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(m, dict) or m.get("format") != MARKER_FORMAT or not isinstance(m.get("entries"), list):
        return None
    return {e for e in m["entries"] if isinstance(e, str) and "/" not in e and e not in ("", ".", "..")}


def foreign_entries(folder: Path) -> list[Path]:
    """Entries of an existing folder that treegen did not write (all of them when it carries no marker)."""
    owned = owned_entries(folder) or set()
    return [p for p in folder.iterdir() if p.name != MARKER and p.name not in owned and p.name not in DISPOSABLE]


def is_treegen_json(path: Path) -> bool:
    """A JSON object whose "format" names one of treegen's documents (a report, metrics, a tree file)."""
    try:
        if path.stat().st_size > 256 << 20:
            return False
        obj = json.loads(path.read_bytes())
    except (OSError, ValueError):
        return False
    return isinstance(obj, dict) and isinstance(obj.get("format"), str) and obj["format"].startswith("treegen.")


def _marker_bytes(entries, command: str) -> bytes:
    doc = {"format": MARKER_FORMAT, "version": MARKER_VERSION, "written_by": command, "entries": sorted(entries)}
    return (json.dumps(doc, indent=1, sort_keys=True) + "\n").encode()


# --- writing ------------------------------------------------------------------------------------------------------
def write_folder(folder: Path | str, build: Callable[[Path], None] | dict[str, bytes], command: str,
                 keep_other_outputs: bool = False) -> Path:
    """Build the output set in a hidden sibling, then swap it in for `folder`; returns folder.

    build: file name -> bytes, or a function that writes the set into the folder it is given.
    keep_other_outputs: entries an earlier treegen command wrote into folder (and this set does not replace) are
    carried into the new folder (hard links), so e.g. `export --format c` keeps the .py an earlier export wrote.
    """
    given = check_folder(folder)
    folder = Path(os.path.abspath(given))
    new = Path(tempfile.mkdtemp(prefix=f".{folder.name}{TEMP_TAG}new-{os.getpid()}-", dir=folder.parent))
    try:
        (new / MARKER).write_bytes(_marker_bytes([], command))  # an unfinished set is still marked as treegen's
        if callable(build):
            build(new)
        else:
            for name, data in build.items():
                _write_bytes(new / name, data)
        written = {p.name for p in new.iterdir() if p.name != MARKER}
        if keep_other_outputs and folder.is_dir():
            for name in sorted((owned_entries(folder) or set()) - written):
                src = folder / name
                if src.exists() or src.is_symlink():
                    _link_copy(src, new / name)
                    written.add(name)
        _step("built")
        (new / MARKER).write_bytes(_marker_bytes(written, command))
        os.chmod(new, 0o755)  # mkdtemp makes 0700; outputs are meant to be shared
        _swap_in(new, folder)
    except BaseException:
        shutil.rmtree(new, ignore_errors=True)
        raise
    return given


def write_file(path: Path | str, data: bytes, what: str = "--report") -> Path:
    """Write one file atomically (a hidden temp sibling, then a rename); replaces only a treegen JSON file."""
    given = check_file(path, what)
    path = Path(os.path.abspath(given))
    remove_stale_temps(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}{TEMP_TAG}new-{os.getpid()}-", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; outputs are meant to be shared
        _step("file written")
        os.replace(tmp, path)
    except BaseException:
        if os.path.lexists(tmp):
            os.unlink(tmp)
        raise
    return given


def _write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    os.chmod(path, 0o644)


def _link_copy(src: Path, dst: Path) -> None:
    """Carry an earlier output over without copying its bytes (hard links; a copy where links are refused)."""
    def link(a, b):
        try:
            os.link(a, b)
        except OSError:
            shutil.copy2(a, b)

    if src.is_dir() and not src.is_symlink():
        shutil.copytree(src, dst, copy_function=link, symlinks=True)
    elif src.is_symlink():
        os.symlink(os.readlink(src), dst)
    else:
        link(src, dst)


def _swap_in(new: Path, folder: Path) -> None:
    """Put the finished folder at `folder`; the old one (ours, checked) goes to a hidden sibling and is removed."""
    if not folder.exists():
        _step("rename new")
        os.rename(new, folder)
        return
    if _exchange(new, folder):  # now `new` holds the old set
        try:
            _step("exchanged")
        finally:
            shutil.rmtree(new, ignore_errors=True)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{folder.name}{TEMP_TAG}old-{os.getpid()}-", dir=folder.parent))
    moved = False
    try:
        _step("rename old")
        os.rename(folder, old / folder.name)
        moved = True
        _step("rename new")
        os.rename(new, folder)
        moved = False  # the new set is in place: from here on a failure keeps it
        _step("renamed")
    except BaseException:
        if moved:  # put the old set back where it was
            os.rename(old / folder.name, folder)
        raise
    finally:
        shutil.rmtree(old, ignore_errors=True)


def _exchange(a: Path, b: Path) -> bool:
    """Atomically exchange two paths (Linux renameat2); False where the system cannot, so the caller falls back."""
    if os.environ.get("TREEGEN_NO_RENAME_EXCHANGE"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    _step("exchange")
    if fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (38, 22, 95):  # ENOSYS, EINVAL, EOPNOTSUPP: this kernel or filesystem cannot exchange
        return False
    raise OSError(err, os.strerror(err), str(b))


def remove_stale_temps(target: Path) -> None:
    """Remove hidden temp siblings of target that a killed treegen left (their process is gone).

    A killed two-rename swap can leave the old set moved aside and no folder at target: it is moved back first.
    """
    parent = target.parent
    if not parent.is_dir():
        return
    prefix = f".{target.name}{TEMP_TAG}"
    for p in parent.iterdir():
        if not p.name.startswith(prefix):
            continue
        parts = p.name[len(prefix):].split("-")
        if len(parts) < 3 or parts[0] not in ("new", "old") or not parts[1].isdigit():
            continue
        if process_alive(int(parts[1])) and int(parts[1]) != os.getpid():
            continue  # another treegen is writing right now
        moved_aside = p / target.name
        if parts[0] == "old" and not os.path.lexists(target) and moved_aside.is_dir():
            os.rename(moved_aside, target)
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            try:
                p.unlink()
            except OSError:
                pass


def process_alive(pid: int) -> bool:
    """Whether a process of this id exists (a temp whose writer is alive is left alone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
