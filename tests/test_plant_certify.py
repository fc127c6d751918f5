"""What a certificate of a plant rests on is the plant's own value (Plant.certify): certify reads it, a user's plant
states it (a plant TOML file only "none" with its reason; a module:factory plant anything), and it is checked."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from treegen import plants
from treegen.certify.linearised import LinearisedSpec, stand_in
from treegen.certify.run import CertifyConfig, _plant_spec
from treegen.cli import main
from treegen.errors import TreegenError
from treegen.plants.dynamics import EQUATIONS, LINEARISED, MUJOCO, NONE, Certify

ROOT = Path(__file__).resolve().parents[1]
IDP_SPEC = ROOT / "verify" / "certify-idp.toml"
MC_SPEC = ROOT / "verify" / "certify-mountaincar.toml"
POINT_MASS = (ROOT / "examples" / "plants" / "point_mass.toml").read_text()


def test_every_builtin_plant_states_what_its_certificates_rest_on():
    kinds = {p.id: p.certify.kind for p in plants.registered() if p.source == "builtin"}
    assert kinds["InvertedPendulum-v5"] == MUJOCO and kinds["InvertedDoublePendulum-v5"] == LINEARISED
    assert {k for k, v in kinds.items() if v == EQUATIONS} == {p.id for p in plants.registered()
                                                               if p.source == "builtin" and p.dynamics is not None}
    assert all(p.certify.reason for p in plants.registered() if p.certify.kind == NONE)


def test_the_idp_stand_in_is_sin_as_angle_and_cos_as_one():
    sm = stand_in(plants.get("InvertedDoublePendulum-v5").certify.linearisation)
    x = np.array([0.1, 0.02, -0.03, 0.4, 0.5, 0.6])
    assert np.array_equal(sm.M @ x + sm.o, [0.1, 0.02, -0.03, 1.0, 1.0, 0.4, 0.5, 0.6, 0.0])
    assert np.array_equal(sm.bound, [1.0, math.pi / 2, math.pi / 2, 10.0, 10.0, 10.0])


def test_the_plant_value_is_checked():
    idp, mc = plants.get("InvertedDoublePendulum-v5"), plants.get("MountainCarContinuous-v0")
    with pytest.raises(ValueError, match="needs its reason"):
        Certify(NONE)
    with pytest.raises(ValueError, match="goes with certify kind"):
        Certify(LINEARISED)
    with pytest.raises(ValueError, match="goes with `dynamics`"):
        replace(mc, certify=Certify(NONE, reason="x"))
    with pytest.raises(ValueError, match="needs engine"):
        replace(mc, engine="gymnasium", dynamics=None, certify=idp.certify)
    with pytest.raises(ValueError, match="observation entries"):
        replace(idp, observation=idp.observation[:-1], reset_low=idp.reset_low[:-1], reset_high=idp.reset_high[:-1],
                plot_signals=(), features=())


def test_certify_routes_on_the_plant_value_not_its_id(monkeypatch, tmp_path):
    """A user's plant carrying a linearisation is certified on it; one stating none is refused with its reason."""
    monkeypatch.setattr(plants, "_EXTRA", {})
    mine = plants.register(replace(plants.get("InvertedDoublePendulum-v5"), id="MyDoublePendulum-v0",
                                   source="test"))
    spec = _plant_spec(CertifyConfig(spec=IDP_SPEC, tree=None, plant=mine.id))
    assert isinstance(spec, LinearisedSpec) and spec.plant is mine and spec.lin is mine.certify.linearisation
    plants.register(replace(mine, id="Refused-v0", certify=Certify(NONE, reason="its motor slips")))
    with pytest.raises(TreegenError, match="Refused-v0 has no analytic dynamics, and no linearisation to certify "
                                           "on: its motor slips"):
        _plant_spec(CertifyConfig(spec=IDP_SPEC, tree=None, plant="Refused-v0"))


def test_a_plant_file_says_it_cannot_be_certified_and_certify_repeats_why(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(plants, "_EXTRA", {})
    path = tmp_path / "pm.toml"
    path.write_text(POINT_MASS + '\n[certify]\nkind = "none"\nreason = "the puck slides on ice nobody modelled"\n')
    assert main(["certify", str(ROOT / "verify" / "trees" / "mountain_car.json"), "--spec", str(MC_SPEC),
                 "--plant", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("treegen: error: ") and "\n" not in err
    assert "PointMass-v0 has no analytic dynamics" in err and "the puck slides on ice nobody modelled" in err


@pytest.mark.parametrize("table, field", [
    ('kind = "linearised"\nreason = "x"', "'certify.kind'"),
    ('kind = "none"', "'certify.reason'"),
    ('kind = "none"\nreason = "x"\nproof = 1', "'certify.proof'"),
])
def test_a_plant_file_can_only_say_none_with_a_reason(capsys, tmp_path, table, field):
    path = tmp_path / "bad.toml"
    path.write_text(POINT_MASS + f"\n[certify]\n{table}\n")
    assert main(["plants", "--plant", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("treegen: error: ") and str(path) in err and field in err and "\n" not in err
