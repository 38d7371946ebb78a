"""What the jax trainer cannot do is refused up front, naming the field."""

import pytest

from opsrl.config import TrainConfig
from opsrl.errors import ConfigError


def test_jax_trainer_refuses_a_shield_file():
    # The jitted shield is the task's default lookup table; a file (e.g. the robust od_clock
    # shield, whose labels the jitted environment does not compute) would be silently ignored.
    with pytest.raises(ConfigError, match=r"shield_file.*trainer: jax"):
        TrainConfig(trainer="jax", shield_file="robust.json")
    assert TrainConfig(trainer="sb3", shield_file="robust.json").shield_file == "robust.json"
