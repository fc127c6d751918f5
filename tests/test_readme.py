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
