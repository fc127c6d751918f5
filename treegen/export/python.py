"""The Python exporter: one standalone module (standard library only) with act(obs) and explain(obs)."""

from __future__ import annotations

from treegen.export.formatting import INDENT
from treegen.resources import jinja_env


def render(context: dict) -> dict[str, str]:
    """File name -> text for one lowered tree."""
    text = jinja_env().get_template("py/controller.py.j2").render(**context, indent=INDENT["py"])
    return {f"{context['name']}.py": text}
