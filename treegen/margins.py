"""A robustness result (treegen robustness's JSON) as text, a table and a plot: read by robustness and the report.

Kept apart from treegen.robustness, which runs policies (and so may load torch), so the report can show a result.
"""

from __future__ import annotations

from pathlib import Path


def format_margin(ax: dict) -> str:
    """One axis' margin as text: the level, ">= level" when every level held, or "none" (with the next success)."""
    if ax["margin"] is None:
        first = ax["success"][0]
        return f"none ({first:.0%} at {ax['levels'][0]:g})"
    text = f"{ax['margin']:g}"
    if ax["saturated"]:
        return f">= {text}"
    nxt = ax["levels"][ax["levels"].index(ax["margin"]) + 1]
    return f"{text} ({ax['success'][ax['levels'].index(ax['margin']) + 1]:.0%} at {nxt:g})"


def format_table(result: dict) -> str:
    """Markdown: one row per policy, one column per axis, each cell the margin (and the next level's success)."""
    head, rows = margin_rows(result)
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"] + ["| " + " | ".join(r) + " |" for r in rows]
    n = result["config"]["episodes"]
    return "\n".join(lines) + (f"\n\n{n} episodes per level; margin = the last level of the unbroken run of 100% "
                               "success from the mildest level.\n")


def plot(result: dict, path: Path) -> None:
    """Success against severity, one panel per axis, every policy a line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes = list(result["axes"])
    cols = min(3, len(axes))
    rows = (len(axes) + cols - 1) // cols
    fig, grid = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False)
    for k, a in enumerate(axes):
        ax = grid[k // cols][k % cols]
        for name, pol in result["policies"].items():
            d = pol["axes"][a]
            ax.plot(d["levels"], [100 * s for s in d["success"]], marker="o", label=name)
        info = result["axes"][a]
        ax.set_xlabel(f"{a} ({info['unit']})" if info["unit"] else a)
        ax.set_ylabel("success (%)")
        ax.set_ylim(-5, 105)
        ax.grid(alpha=0.3)
    for k in range(len(axes), rows * cols):
        grid[k // cols][k % cols].axis("off")
    grid[0][0].legend(fontsize=8)
    fig.suptitle(f"robustness: {result['config']['episodes']} episodes per level")
    fig.tight_layout()
    fig.savefig(path, dpi=100, metadata={"Software": None})
    plt.close(fig)


def margin_rows(result: dict) -> tuple[list[str], list[list[str]]]:
    """The table's header (one column per axis, with its unit) and one row of margins per policy."""
    axes = list(result["axes"])
    head = ["margin"] + [f"{a} ({result['axes'][a]['unit']})" if result["axes"][a]["unit"] else a for a in axes]
    rows = [[name] + [format_margin(pol["axes"][a]) for a in axes] for name, pol in result["policies"].items()]
    return head, rows
