"""The README's install and test commands are exactly the ones CI runs."""

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _ci_command(marker: str) -> str:
    lines = (ROOT / ".ci" / "run").read_text().splitlines()
    return lines[lines.index(f"# README: {marker}") + 1].strip()


def test_ci_runs_the_readme_commands():
    readme = (ROOT / "README.md").read_text()
    for marker in ("install", "test"):
        assert f"```sh\n{_ci_command(marker)}\n```" in readme


def test_readme_names_the_main_job():
    assert "```sh\ntreegen pipeline --out out\n```" in (ROOT / "README.md").read_text()


def test_the_plants_paragraph_is_the_committed_grid():
    """Each "NAME tree against teacher (L leaves" in the README's plants paragraph is that row of plants.json."""
    import json
    import re
    readme = (ROOT / "README.md").read_text()
    para = " ".join(readme[readme.index("- **Results across plants**"):
                           readme.index("- **Certificates on the analytic plants**")].split())
    rows = json.loads((ROOT / "docs" / "results-plants" / "plants.json").read_text())["rows"]

    def row(name):
        return next(r for r in rows if r["plant"].startswith(name + "-"))

    claims = re.findall(r"(\w+) (-?[0-9.]+) against (-?[0-9.]+) \(([0-9]+) leaves", para)
    assert len(claims) == 7
    for name, tree, teacher, leaves in claims:
        r = row(name)
        assert (f"{r['tree']['mean_return']:.1f}", f"{r['teacher']['mean_return']:.1f}", r["tree"]["leaves"]) == \
            (tree, teacher, int(leaves)), name
    r = row("Pendulum")
    assert f"Pendulum's {r['tree']['leaves']}-leaf tree returns {r['tree']['mean_return']:.1f} against " \
           f"{r['teacher']['mean_return']:.1f}" in para
