"""Regenerate generated/ from generated/tree.json: the controller in every format, each rule beside its code.

    python -m treegen.export.regenerate [--dir generated]

generated/ doubles as documentation, so it is exported with `--comments rules` (every node and leaf states its
rule beside the code, and the C has <name>_rule); `treegen export` defaults to `--comments minimal`, the same code
without them.

writes <dir>/py/treegen_controller.py, <dir>/c/treegen_controller.{c,h}, <dir>/fmu/treegen_controller.fmu (FMI 2.0),
<dir>/fmu3/treegen_controller.fmu (FMI 3.0).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from treegen.errors import TreegenError
from treegen.export import DEFAULT_NAME, FORMATS, export
from treegen.tree import TreeFileError

GENERATED = Path(__file__).resolve().parents[2] / "generated"
COMMENTS = "rules"  # generated/ is read as documentation


def regenerate(directory: Path = GENERATED, name: str = DEFAULT_NAME) -> list[Path]:
    """Export <directory>/tree.json into <directory>/<format>/ for every format."""
    directory = Path(directory)
    written = []
    for fmt in FORMATS:
        written += export(directory / "tree.json", fmt, directory / fmt, name=name, comments=COMMENTS)
    return written


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m treegen.export.regenerate", description=__doc__.splitlines()[0])
    p.add_argument("--dir", type=Path, default=GENERATED, help="the folder holding tree.json (default: generated/)")
    a = p.parse_args(argv)
    try:
        for path in regenerate(a.dir):
            print(path)
    except (TreegenError, TreeFileError) as e:
        print(f"treegen: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
