"""Where the templates and the shipped teacher live, in a source checkout and in an installed wheel alike."""

from __future__ import annotations

from pathlib import Path


def templates_dir() -> Path:
    """The templates/ folder: beside the package in a checkout, or treegen/templates in a wheel."""
    checkout = Path(__file__).resolve().parent.parent / "templates"
    if checkout.is_dir():
        return checkout
    from importlib.resources import files

    return Path(str(files("treegen.templates")))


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
    """A file of the source checkout (verify/ specs, generated/), or relative to the working folder."""
    checkout = Path(__file__).resolve().parent.parent / relative
    return checkout if checkout.exists() else Path(relative)
