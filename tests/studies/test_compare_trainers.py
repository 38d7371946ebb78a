"""``opsrl compare --trainer sb3|jax``: PPO and shielded PPO train through the trainer
interface, a rerun reuses every part, and the report reads the directory."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from opsrl.agents import trainers
from opsrl.studies import compare as cmp
from opsrl.studies.compare import Preset

TINY = Preset(ppo_timesteps=3072, ga_generations=2, ga_noise_seeds=2, episodes=2)


# sb3 is slow here (~40 s); tests/studies/test_compare.py trains compare's agents with it too
@pytest.mark.parametrize("trainer", [pytest.param("sb3", marks=pytest.mark.slow), "jax"])
def test_compare_trains_and_reuses_with_either_trainer(tmp_path: Path, trainer: str) -> None:
    out = tmp_path / "cmp"
    kw = {"progress": False, "preset_override": TINY, "process_backends": False}
    res = cmp.compare("stationkeep", "quick", out, trainer=trainer, log=lambda _m: None, **kw)
    for name, shielded in (("ppo", False), ("shielded_ppo", True)):
        run = trainers.load_run(out / name)
        assert run.cfg.trainer == trainer and (run.shield is not None) == shielded
        doc = json.loads((out / name / "results.json").read_text())
        assert doc["schema"] == "opsrl-results/2" and doc["trainer"] == trainer
    assert res.agents["PPO"].interactions == 3072 and res.seeds == [0]
    # Fig. 9's curve from either trainer's metrics.csv (episodes of 128 decisions end at 3072)
    curve = res.fig9.ppo
    assert curve is not None and curve.interactions[-1] == 3072
    # TensorBoard events for either trainer, the same numbers as metrics.csv
    from tests.agents.test_trainers import tb_scalars

    tb = tb_scalars(next((out / "ppo").rglob("events.out.tfevents.*")).parent)
    assert tb, "no TensorBoard scalars"
    if trainer == "jax":
        import pandas as pd

        m = pd.read_csv(out / "ppo" / "metrics.csv")
        assert [v for _, v in tb["train/episodes"]] == m["episodes"].astype(float).tolist()
        assert [s for s, _ in tb["train/episodes"]] == m["num_timesteps"].tolist()
    settings = json.loads((out / "compare.json").read_text())
    assert settings["trainer"] == trainer and settings["schema"] == "opsrl-compare/2"
    logs: list[str] = []
    again = cmp.compare("stationkeep", "quick", out, trainer=trainer, log=logs.append, **kw)
    assert again.agents == res.agents  # every part reused: the same numbers
    assert not [m for m in logs if "kept" not in m]
    from opsrl.report import write_report

    assert write_report(out).is_file()
    # the robustness study takes the compare's agents (``--agents-from``), whichever trainer
    from opsrl.studies.robustness import Preset as RobPreset
    from opsrl.studies.robustness import robustness

    rob = robustness("stationkeep", RobPreset(points=2, samples=1), tmp_path / "rob",
                     agents_from=out, workers=1, progress=False)  # fmt: skip
    assert {"PPO", "shielded PPO"} <= set(rob.agents)
    assert len(rob.agents["PPO"].points) == 4
