"""GA timeline optimiser: batched fitness, exact interaction counts, resume, determinism."""

from __future__ import annotations

import itertools
import json
import random
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pytest

from opsrl.agents.timeline_ga import (
    GAConfig,
    TimelinePolicy,
    evaluate_timelines,
    load_timeline,
    noise_seeds_for,
    run_ga,
)
from opsrl.envs.core import BatchCore
from opsrl.tasks import base
from opsrl.tasks.base import ConfigError, Params, StepOut, Task, register_task
from opsrl.tasks.observation import Feature, ObservationModels, Quantity

# -- a hand-made batched toy task whose optimum is known ---------------------------------
# Reward 1/H when the mode equals t % 3; choosing mode 2 when t % 3 != 2 fails (-1, end).
# Optimum: the timeline 0, 1, 2, 0, 1, 2, ... with fitness exactly 1.


@dataclass(frozen=True)
class ToyParams(Params):
    n_decisions: int = 12
    ic: str = "random"

    def sample(self, rng: np.random.Generator) -> None:
        return None


class ToyState(NamedTuple):
    t: Any


class ToyBackend:
    def __init__(self, params: ToyParams, n_envs: int) -> None:
        self.params = params

    def initial_state(self, ics: Sequence[None]) -> ToyState:
        return ToyState(np.zeros(len(ics), dtype=np.int64))

    def step(self, state: ToyState, modes: Any, noise: Any, obs_model: str) -> Any:
        t = state.t
        fail = (modes == 2) & (t % 3 != 2)
        reward = np.where(fail, -1.0, (modes == t % 3) / self.params.n_decisions)
        new = ToyState(t + 1)
        return new, StepOut(reward, fail.astype(np.int64), {}, self.observe(new, obs_model))

    def observe(self, state: ToyState, obs_model: str) -> Any:
        return (state.t[:, None] / self.params.n_decisions).astype(np.float32)

    def summary(self, state: ToyState) -> dict[str, Any]:
        return {"t": state.t}


def _toy_task() -> Task:
    return Task(
        name="toy_ga",
        mode_names=("a", "b", "c"),
        observations=ObservationModels(
            quantities=(Quantity("t"),), models={"ldr": (Feature("t", scale="n_decisions"),)}
        ),
        failure_reasons=("none", "bad_c"),
        params_type=ToyParams,
        backends={"default": ToyBackend},
        default_backend="default",
        safety_model_factory=None,
        env_ids=(),
    )


@pytest.fixture(autouse=True, scope="module")
def _toy_registered() -> Any:
    """The toy task exists only while these tests run (the conformance suite runs on every
    registered task, and this one has no safety model)."""
    register_task("toy_ga", _toy_task)
    yield
    base._REGISTERED.pop("toy_ga", None)
    base._LOADED.pop("toy_ga", None)


def toy_episode(genes: Sequence[int]) -> tuple[float, int]:
    """Independent plain-Python reference: (episode reward, decisions simulated)."""
    h, total = len(genes), 0.0
    for t, m in enumerate(genes):
        if m == 2 and t % 3 != 2:
            return total - 1.0, t + 1
        total += (m == t % 3) / h
    return total, h


def test_evaluate_timelines_matches_hand_values() -> None:
    core = BatchCore("toy_ga", 3, autoreset=False)
    genomes = np.array(
        [
            [0, 1, 2] * 4,  # optimum: 12 hits
            [0, 2] + [0] * 10,  # fails at t = 1 after one hit: 1/12 - 1, 2 decisions
            [1] * 12,  # hits at t = 1, 4, 7, 10: 4/12
        ]
    )
    ev = evaluate_timelines(core, genomes, [0])
    np.testing.assert_allclose(ev.fitness, [1.0, 1 / 12 - 1.0, 4 / 12])
    np.testing.assert_array_equal(ev.lengths[:, 0], [12, 2, 12])
    np.testing.assert_array_equal(ev.failures[:, 0], [0, 1, 0])
    with pytest.raises(ValueError, match="autoreset"):
        evaluate_timelines(BatchCore("toy_ga", 3), genomes, [0])


def _saved(out: Path) -> dict[str, Any]:
    return json.loads((out / "ga_state.json").read_text())


def test_interactions_are_the_decisions_simulated_per_generation(tmp_path: Path) -> None:
    cfg = GAConfig(task="toy_ga", population=10, generations=0, indpb=0.2, seed=3)
    run_ga(cfg, tmp_path)
    st = _saved(tmp_path)
    expect = sum(toy_episode(g)[1] for g in st["population"])
    assert st["interactions"] == expect
    assert st["interactions_new"] == expect  # generation 0: every individual is new
    np.testing.assert_allclose(st["fitness"], [toy_episode(g)[0] for g in st["population"]])
    total = expect
    for gen in (1, 2, 3):
        run_ga(cfg.__class__(**{**cfg.to_dict(), "generations": gen}), tmp_path, resume=True)
        st = _saved(tmp_path)
        total += sum(toy_episode(g)[1] for g in st["population"])
        assert st["generation"] == gen
        assert st["interactions"] == total
        assert st["interactions_new"] <= st["interactions"]
        assert [h["interactions"] for h in st["history"]][-1] == total


def test_ga_reaches_the_known_optimum_and_improves() -> None:
    pol = run_ga(GAConfig(task="toy_ga", population=24, generations=80, indpb=1 / 12, seed=0))
    best = [h["best_so_far"] for h in pol.history]
    assert all(b2 >= b1 for b1, b2 in itertools.pairwise(best))
    assert best[-1] > best[0]
    assert pol.fitness == pytest.approx(1.0)
    assert pol.modes.tolist() == [0, 1, 2] * 4
    assert pol.interactions == pol.history[-1]["interactions"]


def test_same_seed_same_result_and_resume_equals_uninterrupted(tmp_path: Path) -> None:
    cfg = GAConfig(task="toy_ga", population=8, generations=6, indpb=0.1, seed=7)
    state = random.getstate()
    a = run_ga(cfg)
    assert random.getstate() == state  # the GA's own random state, the global one untouched
    b = run_ga(cfg)
    assert a.to_dict() == b.to_dict()
    c = run_ga(GAConfig(**{**cfg.to_dict(), "seed": 8}))
    assert c.history != a.history
    # "interrupted" after 2 generations, then resumed to 6
    run_ga(GAConfig(**{**cfg.to_dict(), "generations": 2}), tmp_path)
    resumed = run_ga(cfg, tmp_path, resume=True)
    assert resumed.history == a.history
    assert resumed.modes.tolist() == a.modes.tolist()
    assert load_timeline(tmp_path / "timeline.json").to_dict() == resumed.to_dict()
    with pytest.raises(ConfigError, match="holds a GA run"):
        run_ga(cfg, tmp_path)
    with pytest.raises(ConfigError, match="differs"):
        run_ga(GAConfig(**{**cfg.to_dict(), "indpb": 0.5}), tmp_path, resume=True)


def test_interrupt_keeps_last_generation(tmp_path: Path) -> None:
    cfg = GAConfig(task="toy_ga", population=6, generations=5, indpb=0.1, seed=1)

    def stop_at_3(row: dict[str, Any]) -> None:
        if row["generation"] == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_ga(cfg, tmp_path, progress=stop_at_3)
    assert _saved(tmp_path)["generation"] == 2  # generation 3 never reached the disk
    assert not (tmp_path / "timeline.json").exists()
    assert run_ga(cfg, tmp_path, resume=True).history == run_ga(cfg).history


def test_noisy_fitness_is_the_mean_over_fixed_noise_seeds() -> None:
    """Stationkeeping (OD draws noise): fitness = mean over K fixed seeds, checked against
    single-spacecraft episodes, K x population x horizon decisions when nothing fails."""
    cfg = GAConfig(
        task="stationkeep",
        population=4,
        generations=1,
        noise_seeds=2,
        task_params={"n_decisions": 6},
        seed=0,
    )
    pol = run_ga(cfg)
    seeds = noise_seeds_for(cfg)
    assert len(seeds) == 2 and pol.config["noise_seeds_used"] == seeds
    rets = []
    for s in seeds:
        core = BatchCore("stationkeep", 1, params=cfg.params(), autoreset=False)
        ev = evaluate_timelines(core, pol.modes[None], [s])
        rets.append(ev.returns[0, 0])
    assert pol.fitness == pytest.approx(np.mean(rets), rel=1e-12)
    assert pol.interactions <= 2 * 4 * 2 * 6  # 2 evaluations of 4 x 2 episodes
    # the same timeline under two noise seeds differs unless it never does OD
    if 1 in pol.modes.tolist():
        assert rets[0] != rets[1]
    assert GAConfig(task="leo", noise_seeds=8).k == 1


def test_timeline_policy_acts_and_round_trips(tmp_path: Path) -> None:
    from opsrl.agents.policy import Policy

    pol = TimelinePolicy("toy_ga", [0, 1, 2], fitness=0.5, interactions=12)
    assert isinstance(pol, Policy)
    obs = np.zeros((4, 1), dtype=np.float32)
    np.testing.assert_array_equal(pol.act(obs, np.array([0, 1, 2, 9])), [0, 1, 2, 2])
    pol.save(tmp_path / "t.json")
    back = load_timeline(tmp_path / "t.json")
    assert back.to_dict() == pol.to_dict()


@pytest.mark.parametrize(
    ("content", "field"),
    [
        ("not json {", "timeline"),
        (json.dumps({"schema": "other/1"}), "schema"),
        (json.dumps({"schema": "opsrl-timeline/1", "task": "nope", "modes": [0]}), "task"),
        (json.dumps({"schema": "opsrl-timeline/1", "task": "toy_ga", "modes": [0, 3]}), "modes[1]"),
        (json.dumps({"schema": "opsrl-timeline/1", "task": "toy_ga", "modes": []}), "modes"),
        (
            json.dumps(
                {"schema": "opsrl-timeline/1", "task": "toy_ga", "modes": [1], "interactions": -1}
            ),
            "interactions",
        ),
    ],
)
def test_bad_timeline_files_name_the_field(tmp_path: Path, content: str, field: str) -> None:
    p = tmp_path / "bad.json"
    p.write_text(content)
    with pytest.raises(ConfigError) as e:
        load_timeline(p)
    assert field in e.value.field
    assert str(p) in str(e.value)


def test_config_validation() -> None:
    with pytest.raises(ConfigError, match="population"):
        GAConfig(task="toy_ga", population=1)
    with pytest.raises(ConfigError, match="indpb"):
        GAConfig(task="toy_ga", indpb=1.5)
    with pytest.raises(ConfigError, match="batched backend"):
        GAConfig(task="leo", backend="basilisk")
