"""The TD3 teacher: a training smoke test, the shipped teacher, safe loading."""

import json

import numpy as np
import pytest
import torch

from treegen.errors import TreegenError
from treegen.teacher import SHIPPED_TEACHER, TD3Config, Teacher, train


def test_training_smoke(tmp_path):
    cfg = TD3Config(total_timesteps=400, learning_starts=200, eval_every=200, eval_episodes=2, buffer_size=1000)
    meta = train(cfg, tmp_path, progress=False)
    assert meta["steps"] == 400 and not meta["solved"]
    assert len(meta["learning_curve"]) == 2
    t = Teacher(tmp_path)
    a = t.act(np.zeros((3, 4)))
    assert a.shape == (3,) and np.all(np.abs(a) <= 3)
    assert json.loads((tmp_path / "teacher.json").read_text())["observation"] == ["x", "theta", "x_dot", "theta_dot"]


def test_shipped_teacher_is_small_and_solved():
    size = sum(p.stat().st_size for p in SHIPPED_TEACHER.iterdir())
    assert size < 1_000_000
    t = Teacher()
    assert t.meta["solved"] and min(t.meta["eval_returns"]) == 1000.0
    # the sign convention every later stage relies on: lean toward +x, push toward +x
    assert t.act(np.array([[0, 0.1, 0, 0.5]]))[0] > 0


def test_pickled_object_is_refused(tmp_path):
    for f in SHIPPED_TEACHER.iterdir():
        (tmp_path / f.name).write_bytes(f.read_bytes())

    class Evil:
        def __reduce__(self):
            return (print, ("pwned",))

    torch.save({"x": Evil()}, tmp_path / "actor.pt")
    with pytest.raises(TreegenError, match="actor.pt: cannot load weights"):
        Teacher(tmp_path)


def test_missing_teacher(tmp_path):
    with pytest.raises(TreegenError, match="no teacher here"):
        Teacher(tmp_path)
