"""Export a tree file as Python, C99 or an FMI 2.0 / 3.0 Co-Simulation FMU; the exporters read only the tree file.

`export(tree_path, fmt, out_dir, name)` writes  py: <name>.py   c: <name>.c, <name>.h   fmu, fmu3: <name>.fmu
Everything is rendered (and the FMU compiled) before anything is written; the set is swapped in whole (outputs.py).
"""

from __future__ import annotations

from pathlib import Path

from treegen import outputs
from treegen import tree as tree_mod
from treegen.errors import TreegenError

FORMATS = ("py", "c", "fmu", "fmu3")
DEFAULT_NAME = "treegen_controller"


def render(tree: tree_mod.Tree, fmt: str, name: str = DEFAULT_NAME, source: str = "tree file") -> dict[str, bytes]:
    """File name -> bytes of one export, written nowhere."""
    from treegen.export import c, fmu, ir, python

    if fmt not in FORMATS:
        raise TreegenError(f"unknown export format {fmt!r}; choose one of {', '.join(FORMATS)}")
    context = ir.lower(tree, name, source=source)
    if fmt == "py":
        return {k: v.encode() for k, v in python.render(context).items()}
    if fmt == "c":
        return {k: v.encode() for k, v in c.render(context).items()}
    return {f"{name}.fmu": fmu.build(context, fmu.FMI3 if fmt == "fmu3" else fmu.FMI2)}


def export(tree_path, fmt: str, out_dir, name: str = DEFAULT_NAME) -> list[Path]:
    """Export the tree file at tree_path into out_dir; returns the paths written."""
    tree_path, out_dir = Path(tree_path), Path(out_dir)
    tree = tree_mod.load(tree_path)
    outputs.check_folder(out_dir)  # before rendering (and compiling): a bad --out is found first
    files = render(tree, fmt, name, source=str(tree_path))
    # the format's files are one set (.c with .h); other formats an earlier export wrote there are kept
    outputs.write_folder(out_dir, files, f"treegen export --format {fmt}", keep_other_outputs=True)
    return [out_dir / file_name for file_name in files]
