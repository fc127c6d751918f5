"""The one home of the C toolchain: which compiler, how it is run, how long it may take, and its build folders.

The compiler is $CC (split like a shell word list) if set, else `cc`. A compile runs in its own process group
with a time limit (TREEGEN_CC_TIMEOUT seconds, default 600); on a timeout, an error or an interrupt the whole
group (driver, cc1, as, ld) is killed, so no compiler outlives treegen. The driver also gets SIGKILL if treegen
itself is killed, even by SIGKILL (Linux: PR_SET_PDEATHSIG on a guarding sh that kills the group). Build folders are `treegen-build-PID-*` in the temp folder; one left by a
killed treegen is removed by the next build.
"""

from __future__ import annotations

import contextlib
import os
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

from treegen.errors import TreegenError
from treegen.outputs import process_alive

DEFAULT_TIMEOUT_S = 600.0
BUILD_PREFIX = "treegen-build-"


def c_compiler() -> list[str]:
    """The C compiler as an argv prefix: $CC if set, else cc; a TreegenError if there is none."""
    cc = shlex.split(os.environ.get("CC", "")) or ["cc"]
    if shutil.which(cc[0]) is None:
        raise TreegenError(f"no C compiler found ({cc[0]!r}); install gcc or clang, or set CC")
    return cc


def timeout_s() -> float:
    """The compile time limit in seconds (TREEGEN_CC_TIMEOUT)."""
    text = os.environ.get("TREEGEN_CC_TIMEOUT", "")
    try:
        value = float(text) if text else DEFAULT_TIMEOUT_S
    except ValueError:
        raise TreegenError(f"TREEGEN_CC_TIMEOUT={text!r}: expected a number of seconds") from None
    if not value > 0:
        raise TreegenError(f"TREEGEN_CC_TIMEOUT={text!r}: must be positive")
    return value


# The compiler runs under a small sh that, when treegen dies (PR_SET_PDEATHSIG sends it SIGTERM), kills its whole
# process group: the driver and the cc1/as/ld it started. Signalling the driver alone would orphan cc1.
_GROUP_GUARD = ['sh', '-c', 'trap "trap - TERM; kill 0" TERM; "$@" & wait $!', 'treegen-cc']


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:
        import ctypes

        ctypes.CDLL(None).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except Exception:
        pass


def run_compiler(args: list[str], cwd=None, what: str = "the C compiler", timeout: float | None = None,
                 output: str = "stderr", tmpdir=None) -> str:
    """Run `$CC args...`; returns its stderr (warnings) or, with output="stdout", what it printed (-E).

    A failure or a timeout is a TreegenError carrying the compiler's own words. tmpdir (default: cwd) becomes the
    compiler's TMPDIR, so its own temporaries (cc*.s) live in treegen's build folder and go with it.
    """
    cmd = [*c_compiler(), *args]
    limit = timeout_s() if timeout is None else timeout
    guarded = [*_GROUP_GUARD, *cmd] if sys.platform.startswith("linux") and shutil.which("sh") else cmd
    scratch = tmpdir if tmpdir is not None else cwd
    env = dict(os.environ, TMPDIR=str(scratch)) if scratch is not None else None
    proc = subprocess.Popen(guarded, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True,
                            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)
    try:
        out, err = proc.communicate(timeout=limit)
    except subprocess.TimeoutExpired:
        _kill_group(proc)
        raise TreegenError(f"{what} took longer than {limit:g} s and was stopped; a smaller tree compiles faster, "
                           "or raise TREEGEN_CC_TIMEOUT (seconds)") from None
    except BaseException:
        _kill_group(proc)
        raise
    if proc.returncode != 0:
        raise TreegenError(f"{what} failed ({shlex.join(cmd)}):\n{(err or out).strip()}")
    return out if output == "stdout" else err


def _kill_group(proc: subprocess.Popen) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)
    with contextlib.suppress(Exception):
        proc.communicate(timeout=10)


@contextlib.contextmanager
def build_dir():
    """A fresh build folder, removed afterwards (and, if a kill prevented that, by the next build)."""
    _remove_stale_builds()
    path = Path(tempfile.mkdtemp(prefix=f"{BUILD_PREFIX}{os.getpid()}-"))
    try:
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)


def _remove_stale_builds() -> None:
    root = Path(tempfile.gettempdir())
    try:
        entries = list(root.iterdir())
    except OSError:
        return
    for p in entries:
        if not p.name.startswith(BUILD_PREFIX) or not p.is_dir() or p.is_symlink():
            continue
        pid = p.name[len(BUILD_PREFIX):].split("-")[0]
        if not pid.isdigit() or process_alive(int(pid)):
            continue
        with contextlib.suppress(OSError):
            if p.stat().st_uid == os.getuid():
                shutil.rmtree(p, ignore_errors=True)
