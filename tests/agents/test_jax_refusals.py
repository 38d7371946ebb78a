"""What the jax trainer cannot do is refused up front, naming the field."""

import pytest

from opsrl.agents import trainers
from opsrl.config import TrainConfig
from opsrl.errors import ConfigError


def test_jax_trainer_refuses_action_masking(tmp_path):
    cfg = TrainConfig(trainer="jax", shield=True, action_masking=True)
    with pytest.raises(ConfigError, match=r"action_masking.*trainer: jax"):
        trainers.get_trainer("jax").check(cfg)
    with pytest.raises(ConfigError, match=r"action_masking.*trainer: jax"):
        trainers.train(cfg, tmp_path / "run")  # refused before anything is written
    assert not (tmp_path / "run").exists()
    assert TrainConfig(trainer="jax", shield_file="robust.json").shield_file == "robust.json"


def test_jax_trainer_refuses_the_sb3_export(tmp_path):
    with pytest.raises(ConfigError, match=r"export_sb3.*trainer: sb3"):
        trainers.train(TrainConfig(trainer="jax"), tmp_path / "run", export_sb3=True)
    assert not (tmp_path / "run").exists()
