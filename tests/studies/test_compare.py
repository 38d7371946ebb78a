"""opsrl compare: Fig. 9 ratio, intervention counts, resumable parts, Table 4 numbers."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from opsrl.studies import compare as cmp
from opsrl.studies.compare import CountingShield, Preset, fig9_ratio, first_reach

TINY = Preset(ppo_timesteps=3072, ga_generations=3, ga_noise_seeds=2, episodes=4)


def test_first_reach_and_fig9_ratio_by_hand() -> None:
    assert first_reach([10, 20, 30, 40], [0.1, 0.5, 0.3, 0.7], 0.5) == 20
    assert first_reach([10, 20], [0.1, 0.2], 0.5) is None
    ga = {
        "history": [
            {"interactions": 100, "best_so_far": 0.2},
            {"interactions": 200, "best_so_far": 0.6},
            {"interactions": 300, "best_so_far": 0.6},
        ]
    }
    r = fig9_ratio(ga, {"interactions": [5, 10, 15], "reward": [0.1, 0.7, 0.2]})
    assert r["reached"] and r["ga_interactions_to_best"] == 200
    assert r["ppo_interactions"] == 10 and r["ratio"] == pytest.approx(10 / 200)
    # PPO never reaches 0.6: ratio at the lower best (0.4): PPO at 15, GA at 200
    r = fig9_ratio(ga, {"interactions": [5, 10, 15], "reward": [0.1, 0.3, 0.4]})
    assert not r["reached"] and r["level"] == 0.4 and r["ratio"] == pytest.approx(15 / 200)


class _FakeShield:
    def __init__(self, pattern: list[list[bool]]) -> None:
        self.pattern = iter(pattern)

    def filter(self, summary: Any, actions: Any) -> tuple[Any, Any]:
        return actions, np.array(next(self.pattern))


def test_counting_shield_per_episode() -> None:
    # batched: 2 episodes from call 0, lengths 3 and 1 (row 1 keeps stepping after its end)
    s = CountingShield(_FakeShield([[True, True], [False, True], [True, True]]))
    for _ in range(3):
        s.filter({}, np.zeros(2))
    assert s.per_episode([3, 1]) == [2, 1]
    # one at a time: episode lengths 2 then 2
    s = CountingShield(_FakeShield([[True], [True], [False], [True]]))
    for _ in range(4):
        s.filter({}, np.zeros(1))
    assert s.per_episode([2, 2]) == [2, 1]


@pytest.fixture(scope="session")
def compare_dir(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A tiny LEO compare, interrupted once in the middle and resumed."""
    out = tmp_path_factory.mktemp("compare")
    real = cmp.evaluate_agent
    calls = {"n": 0}

    def interrupting(spec: dict[str, Any], *a: Any, **k: Any) -> dict[str, Any]:
        calls["n"] += 1
        if calls["n"] == 5:
            raise KeyboardInterrupt
        return real(spec, *a, **k)

    logs: list[str] = []
    cmp.evaluate_agent = interrupting  # type: ignore[assignment]
    try:
        with pytest.raises(KeyboardInterrupt):
            cmp.compare(
                "leo",
                "quick",
                out,
                progress=False,
                preset_override=TINY,
                process_backends=False,
                log=logs.append,
            )
    finally:
        cmp.evaluate_agent = real  # type: ignore[assignment]
    first = sorted(p.name for p in (out / "parts").glob("*.json"))
    resumed: list[str] = []
    results = cmp.compare(
        "leo",
        "quick",
        out,
        progress=False,
        preset_override=TINY,
        process_backends=False,
        log=resumed.append,
    )
    return {"out": out, "first": first, "resumed_log": resumed, "results": results}


def test_compare_resumes_and_reports_exact_counts(compare_dir: dict[str, Any]) -> None:
    out: Path = compare_dir["out"]
    first = compare_dir["first"]
    # before the interrupt: both trainings, the GA and 4 evaluations were written
    assert {"train-ppo.json", "train-shielded-ppo.json", "ga.json"} <= set(first)
    assert len([f for f in first if f.startswith("eval-")]) == 4
    kept = [m for m in compare_dir["resumed_log"] if "kept" in m]
    assert len(kept) == len(first)  # every finished part was reused, not recomputed
    res = json.loads((out / "results.json").read_text())
    assert res == compare_dir["results"].to_json()  # the returned result is what was written
    assert cmp.CompareResult.from_json(res) == compare_dir["results"]
    agents = res["agents"]
    assert set(agents) == set(cmp.AGENTS)
    # interactions: PPO's decisions; GA: 24 individuals x 540 decisions x 4 generations on
    # the deterministic LEO task (K = 1) unless an episode failed early
    assert agents["PPO"]["interactions"] == 3072
    assert agents["shielded PPO"]["interactions"] == 3072
    ga = json.loads((out / "parts" / "ga.json").read_text())
    assert ga["interactions"] == ga["history"][-1]["interactions"] <= 24 * 540 * 4
    assert agents["GA timeline"]["interactions"] == ga["interactions"]
    assert agents["heuristic"]["interactions"] == 0
    # table numbers are the evaluation parts' numbers
    for name in cmp.AGENTS:
        for ic in ("demo", "random"):
            part = json.loads(
                (out / "parts" / f"eval-{cmp.slug(name)}-surrogate-{ic}.json").read_text()
            )
            ev = agents[name]["evaluations"][f"surrogate-{ic}"]
            assert ev["mean"] == pytest.approx(np.mean(part["returns"]))
            assert ev["episodes"] == 4
    # only shielded agents have an intervention rate
    assert agents["PPO"]["evaluations"]["surrogate-random"]["intervention_rate"] is None
    assert agents["shielded PPO"]["evaluations"]["surrogate-random"]["intervention_rate"] >= 0
    # the GA timeline's demo-IC score is its fitness (LEO is deterministic)
    demo = agents["GA timeline"]["evaluations"]["surrogate-demo"]
    assert demo["mean"] == pytest.approx(ga["fitness"]) and demo["std"] == pytest.approx(0)
    table = (out / "table4.md").read_text()
    assert f"{agents['heuristic']['evaluations']['surrogate-random']['mean']:.4f}" in table
    assert table.count("\n| ") == len(cmp.AGENTS)  # one row per agent below the header


def test_traces_mark_shield_overrides(compare_dir: dict[str, Any]) -> None:
    out: Path = compare_dir["out"]
    tr = json.loads((out / "parts" / "trace-shielded-ppo.json").read_text())
    n = len(tr["modes"])
    assert len(tr["shield_intervened"]) == n and len(tr["summary"]["stored_charge_wh"]) == n + 1
    # where the shield intervened the executed mode differs from the proposed one
    for p, m, iv in zip(tr["proposed"], tr["modes"], tr["shield_intervened"], strict=True):
        assert (p != m) == iv
    assert tr["return"] == pytest.approx(sum(tr["reward"]))
    assert {lim["key"] for lim in tr["limits"]} >= {"stored_charge_wh", "wheel_speed_max_rpm"}


def test_bad_preset_is_a_config_error(tmp_path: Path) -> None:
    from opsrl.cli import main

    assert main(["compare", "--task", "leo", "--preset", "huge", "--out", str(tmp_path)]) == 2
    assert main(["compare", "--task", "nope", "--out", str(tmp_path)]) == 2


def test_a_compare_dir_refuses_other_settings(compare_dir: dict[str, Any], tmp_path: Path) -> None:
    from opsrl.tasks.base import ConfigError

    other = Preset(ppo_timesteps=6144, ga_generations=3, ga_noise_seeds=2, episodes=4)
    with pytest.raises(ConfigError, match="other settings"):
        cmp.compare(
            "leo",
            "quick",
            compare_dir["out"],
            progress=False,
            preset_override=other,
            process_backends=False,
        )
    (tmp_path / "x.txt").write_text("user data")
    with pytest.raises(ConfigError, match="not a compare directory"):
        cmp.compare("leo", "quick", tmp_path, progress=False, preset_override=other)
    assert (tmp_path / "x.txt").read_text() == "user data"


@pytest.mark.slow
@pytest.mark.basilisk
def test_compare_on_basilisk_in_parallel_processes(tmp_path: Path) -> None:
    pytest.importorskip("Basilisk")
    tiny = Preset(ppo_timesteps=3072, ga_generations=1, episodes=2, process_episodes=1)
    res = cmp.compare("leo", "quick", tmp_path, progress=False, preset_override=tiny, workers=2)
    assert res.backends == ["surrogate", "basilisk"]
    for name, row in res.agents.items():
        b = row.evaluations["basilisk-demo"]
        assert b.episodes == 1 and b.backend == "basilisk"
        if name != "random":  # deterministic agents: the surrogate's demo score, within the gap
            assert b.mean == pytest.approx(row.evaluations["surrogate-demo"].mean, abs=0.02)


def test_task_params_reach_every_agent(compare_dir: dict[str, Any], tmp_path: Path) -> None:
    """A Table 5 variant (7 W load) is trained, optimised and evaluated as asked."""
    from opsrl.agents.trainers import load_run
    from opsrl.cli import main

    res = cmp.compare(
        "leo",
        "quick",
        tmp_path / "load7",
        progress=False,
        preset_override=TINY,
        process_backends=False,
        log=lambda _m: None,
        task_params={"load_w": 7.0},
    )
    settings = json.loads((tmp_path / "load7" / "compare.json").read_text())
    assert settings["task_params"] == {"load_w": 7.0}
    cfg = load_run(tmp_path / "load7" / "ppo").cfg  # compare's default trainer: jax
    assert cfg.trainer == "jax" and cfg.task_params == {"load_w": 7.0}
    ga = json.loads((tmp_path / "load7" / "parts" / "ga.json").read_text())
    assert ga["config"]["task_params"] == {"load_w": 7.0}
    # a 2 W larger load drains the battery faster: the heuristic's demonstration score drops
    nominal = compare_dir["results"].agents["heuristic"]
    loaded = res.agents["heuristic"]
    demo = "surrogate-demo"
    assert loaded.evaluations[demo].mean < nominal.evaluations[demo].mean
    argv = ["compare", "--task", "leo", "--param", "load_w=-1", "--out", str(tmp_path / "bad")]
    assert main(argv) == 2 and not (tmp_path / "bad").exists()
