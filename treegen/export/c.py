"""The C99 exporter: <name>.c and <name>.h with <name>_act, <name>_path, <name>_self_test (--comments rules: <name>_rule)."""

from __future__ import annotations

from treegen.export.formatting import INDENT
from treegen.resources import jinja_env


def render(context: dict) -> dict[str, str]:
    """File name -> text for one lowered tree."""
    env = jinja_env()
    name = context["name"]
    return {f"{name}.h": env.get_template("c/controller.h.j2").render(**context, indent=INDENT["c"]),
            f"{name}.c": env.get_template("c/controller.c.j2").render(**context, indent=INDENT["c"])}
