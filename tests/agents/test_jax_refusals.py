"""What the jax trainer cannot do is refused up front, naming the field."""

import pytest

from opsrl.config import TrainConfig
from opsrl.errors import ConfigError


def test_jax_trainer_refuses_action_masking():
    with pytest.raises(ConfigError, match=r"action_masking.*trainer: jax"):
        TrainConfig(trainer="jax", shield=True, action_masking=True)
    assert TrainConfig(trainer="jax", shield_file="robust.json").shield_file == "robust.json"
