"""The README's certificate claims are the committed specs' expectations, which .ci/run holds every result to."""

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = " ".join((ROOT / "README.md").read_text().split())  # a claim may wrap anywhere


def spec(name: str) -> dict:
    doc = tomllib.loads((ROOT / "verify" / name).read_text())
    return {c["name"]: {"expect": "certified", **c} for c in doc["certificate"]}  # the spec readers' default


def test_the_default_tree_claim_is_the_generated_spec():
    certs = spec("certify-generated.toml")
    assert "the shipped tree is **certified for all time**" in README
    assert {c["expect"] for c in certs.values()} == {"certified"}  # every certificate behind "for all time"
    kick = certs["reach-kick"]["box"]["theta_dot"]
    claimed = float(re.search(r"reset box plus a kick of up to ([0-9.]+) rad/s either way", README).group(1))
    assert kick == [-claimed, claimed]
    # the default spec runs the same certificates, so plain `treegen certify generated/tree.json` says the same
    default = spec("certify-default.toml")
    assert set(default) == set(certs) and default["reach-kick"]["box"] == certs["reach-kick"]["box"]


def test_the_analytic_plant_claims_are_their_specs():
    assert spec("certify-mountaincar.toml")["reach-flag"]["expect"] == "certified"
    assert "proves 100% of the Gymnasium start set" in README
    swing = spec("certify-pendulum.toml")["swing-up"]
    claimed = float(re.search(r"Pendulum's swing-up is ([0-9.]+)% proved", README).group(1))
    assert swing["expect"] == "unknown" and round(100 * swing["expect_proved"], 2) == claimed
    assert spec("certify-pendulum.toml")["top"]["expect"] == "certified"
    cartpole = spec("certify-cartpole.toml")
    assert cartpole["sliding"]["expect"] == "certified" and cartpole["sliding"]["shape"] == "sliding"
    forever = cartpole["balance-forever"]
    assert forever["expect"] == "certified" and forever["into"] == "sliding"
    assert "CartPole is **certified for all time**" in README and "(`balance-forever`," in README
