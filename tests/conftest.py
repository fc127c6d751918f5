"""Fixtures every test module shares: the sample tree, the FMU exported from it (built once per session), and the
one check that a piece of treegen runs without torch or scikit-learn."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SAMPLE_TREE = ROOT / "tests" / "data" / "sample_tree.json"
HEAVY = ("torch", "sklearn")


def run_without_heavy_imports(code: str, cwd=ROOT) -> subprocess.CompletedProcess:
    """Run code in a fresh interpreter and fail if it imported torch or scikit-learn (or failed itself)."""
    check = textwrap.dedent(code) + textwrap.dedent(f"""
        import sys as _sys
        _bad = sorted(m for m in _sys.modules if m.split('.')[0] in {HEAVY!r})
        assert not _bad, f"imported {{_bad}}"
    """)
    proc = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, cwd=cwd)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc


@pytest.fixture(scope="session")
def sample_tree_path() -> Path:
    return SAMPLE_TREE


@pytest.fixture(scope="session")
def sample_tree():
    from treegen import tree as tree_mod

    return tree_mod.load(SAMPLE_TREE)


@pytest.fixture(scope="session")
def sample_fmu(tmp_path_factory) -> Path:
    """The sample tree exported as an FMU, once per session (compiling it takes seconds); tests only read it."""
    import platform

    if not (sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64")):
        pytest.skip("the FMU binary is built for linux64 only")
    from treegen.export import export

    out = tmp_path_factory.mktemp("sample_fmu")
    paths = [p for p in export(SAMPLE_TREE, "fmu", out, name="treegen_controller") if p.suffix == ".fmu"]
    assert len(paths) == 1
    return paths[0]


@pytest.fixture(scope="session")
def sample_fmu3(tmp_path_factory) -> Path:
    """The sample tree exported as an FMI 3.0 FMU, once per session; tests only read it."""
    import platform

    if not (sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64")):
        pytest.skip("the FMU binary is built for linux64 only")
    from treegen.export import export

    return export(SAMPLE_TREE, "fmu3", tmp_path_factory.mktemp("sample_fmu3"))[0]
