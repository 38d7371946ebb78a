"""Third-party tasks: discovery through the ``opsrl.tasks`` entry-point group.

A package's metadata (here a hand-written ``*.dist-info`` put on ``sys.path``, as ``pip
install`` would leave it) names ``name = "module:factory"``; ``opsrl`` then lists the task
and every command runs on it without any registration call.
"""

from __future__ import annotations

import pytest

from opsrl.cli import main
from opsrl.tasks import base
from opsrl.tasks.base import ConfigError, get_task, task_names


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    dist = tmp_path / "opsrl_battery_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: opsrl-battery-plugin\nVersion: 0.1\n"
    )
    (dist / "entry_points.txt").write_text(
        "[opsrl.tasks]\nbattery_plugin = tests.conformance.tiny_task:make_plugin_task\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "battery_plugin"
    base._LOADED.pop("battery_plugin", None)


def test_entry_point_task_is_discovered_and_runs(plugin, capsys):
    assert plugin in task_names()
    t = get_task(plugin)
    assert t.name == plugin and t.mode_names == ("science", "charge")
    assert main(["evaluate", "--task", plugin, "--policy", "heuristic", "--episodes", "4"]) == 0
    assert plugin in capsys.readouterr().out


def test_without_the_plugin_the_task_is_unknown():
    assert "battery_plugin" not in task_names()
    with pytest.raises(ConfigError, match="known tasks"):
        get_task("battery_plugin")


def test_import_opsrl_stays_cheap():
    """Registering every task's Gymnasium ids imports no heavy library."""
    import subprocess
    import sys

    code = (
        "import sys, opsrl, gymnasium; "
        "heavy = {m.split('.')[0] for m in sys.modules} & {'numba', 'jax', 'torch', 'Basilisk'}; "
        "assert not heavy, heavy; assert 'opsrl/Stationkeep-v0' in gymnasium.registry"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
