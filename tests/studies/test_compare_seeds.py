"""``opsrl compare`` over several training seeds (issue 20): per-seed rows, the same ICs for
every agent and seed, the statistics of :mod:`opsrl.studies.stats` on the stored arrays, the
verdicts, and old single-seed compare directories."""

from __future__ import annotations

import json
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from opsrl.errors import ConfigError
from opsrl.results.compare import CompareResult
from opsrl.studies import compare as cmp
from opsrl.studies import stats as st
from opsrl.studies.compare import Preset

DATA = Path(__file__).parents[1] / "results" / "data"
TINY = Preset(ppo_timesteps=2048, ga_generations=1, ga_noise_seeds=2, episodes=5, seeds=2,
              ga_seeds=2)  # fmt: skip
SEEDS = [3, 4]
WHERE = "default-random"


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A 2-seed stationkeeping compare (jax: both seeds as one program), evaluate() recorded."""
    out = tmp_path_factory.mktemp("seeds") / "cmp"
    real = cmp.evaluate
    calls: list[dict[str, Any]] = []

    def recording(policy: Any, task: str, **kw: Any) -> Any:
        calls.append({"policy": policy.name, **{k: kw[k] for k in ("ic", "seed", "episodes")}})
        return real(policy, task, **kw)

    cmp.evaluate = recording  # type: ignore[assignment]
    try:
        res = cmp.compare("stationkeep", "quick", out, seeds=SEEDS, progress=False,
                          preset_override=TINY, process_backends=False,
                          log=lambda _m: None)  # fmt: skip
    finally:
        cmp.evaluate = real  # type: ignore[assignment]
    return {"out": out, "res": res, "calls": calls}


def test_rows_per_seed_and_members_on_disk(run: dict[str, Any]) -> None:
    out: Path = run["out"]
    res: CompareResult = run["res"]
    assert res.schema == "opsrl-compare/2" and res.seeds == SEEDS and res.ga_seeds == SEEDS
    n = {"heuristic": 1, "random": 1, "GA timeline": 2, "shielded GA timeline": 2, "PPO": 2,
         "shielded PPO": 2}  # fmt: skip
    for name, k in n.items():
        ev = res.agents[name].evaluations[WHERE]
        assert ev.n_seeds == k and ev.returns is not None and ev.failed is not None
        assert np.shape(ev.returns) == (k, 5) and np.shape(ev.failed) == (k, 5)
        assert ev.mean == pytest.approx(float(np.mean(ev.returns)))
    for s in SEEDS:  # each seed's row is its own evaluation part
        part = json.loads((out / "parts" / f"eval-ppo-s{s}-{WHERE}.json").read_text())
        ev = res.agents["PPO"].evaluations[WHERE]
        assert ev.returns is not None and ev.returns[SEEDS.index(s)] == part["returns"]
        assert (out / "ppo" / f"seed_{s}" / "config.yaml").is_file()
        assert (out / "ga" / f"seed_{s}" / "timeline.json").is_file()
    assert res.agents["PPO"].interactions == 2048
    # the table prints the seeds of every row
    table = (out / "table4.md").read_text()
    for name, k in n.items():
        assert f"| {name} | {k} | " in table
    assert "Training seeds 3-4" in table


def test_every_agent_and_seed_met_the_same_ics(run: dict[str, Any]) -> None:
    calls = run["calls"]
    assert len(calls) == 2 * (1 + 1 + 2 + 2 + 2 + 2)  # 10 members x 2 IC sets
    for ic in ("demo", "random"):
        assert {(c["seed"], c["episodes"]) for c in calls if c["ic"] == ic} == {(cmp.EVAL_SEED, 5)}


def test_statistics_are_stats_py_on_the_stored_arrays(run: dict[str, Any]) -> None:
    res: CompareResult = run["res"]
    for where in ("default-demo", "default-random"):
        evs = {a: r.evaluations[where] for a, r in res.agents.items()}
        scores = {a: np.asarray(e.returns) for a, e in evs.items()}
        fails = {a: np.asarray(e.failed, dtype=bool) for a, e in evs.items()}
        rng = np.random.default_rng([SEEDS[0], zlib.crc32(where.encode())])
        rs = st.draw_resamples({a: v.shape for a, v in scores.items()}, rng)
        want = st.agent_stats(scores, fails, resamples=rs)
        for a, e in evs.items():
            assert e.stats == want[a].to_json()
            assert e.spread == st.seed_spread(scores[a])
            stats = e.statistics
            assert stats is not None and stats.mean.value == pytest.approx(np.mean(scores[a]))
        pois = st.probabilities_of_improvement(scores, st.improvement_pairs(list(scores)),
                                               resamples=rs)  # fmt: skip
        got = {(x, y): e for x, y, e in res.improvements(where)}
        assert set(got) == set(pois) and ("shielded PPO", "PPO") in got
        for k, e in pois.items():
            assert (got[k].value, got[k].lo, got[k].hi) == (e.value, e.interval.lo, e.interval.hi)
    # by hand: the shielded PPO's P(> PPO) on random ICs, ties counted 1/2
    x = np.asarray(res.agents["shielded PPO"].evaluations[WHERE].returns)
    y = np.asarray(res.agents["PPO"].evaluations[WHERE].returns)
    hand = np.mean([(a > b) + 0.5 * (a == b) for j in range(5) for a in x[:, j] for b in y[:, j]])
    assert got_value(res, "shielded PPO", "PPO") == pytest.approx(hand)


def got_value(res: CompareResult, x: str, y: str) -> float:
    return next(e.value for a, b, e in res.improvements(WHERE) if (a, b) == (x, y))


def test_verdicts_follow_the_measured_intervals(run: dict[str, Any]) -> None:
    res: CompareResult = run["res"]
    lines = res.verdict_lines()
    assert [v.text for v in lines] == [c.text for c in st.PAPER_CLAIMS]
    for v in lines:
        assert v.word in ("reproduced", "not reproduced", "inconclusive")
        if v.kind == "improvement":
            assert v.estimate is not None
            e = v.estimate
            want = ("reproduced" if e.lo > 0.5 else "not reproduced" if e.hi < 0.5
                    else "inconclusive")  # fmt: skip
            assert v.word == want
        else:
            assert v.failures is not None
            k, n, _, hi = v.failures
            f = res.agents[v.x].evaluations[f"default-{v.ic_set}"].failed
            assert f is not None and k == int(np.sum(f)) and n == 10
            assert v.word == ("reproduced" if k == 0 else "not reproduced")
            if k == 0:
                assert hi == pytest.approx(1 - 0.025 ** (1 / 10))
    # the same verdicts as stats.judge_claims on the stored arrays and the same draws
    scores, fails, draws = {}, {}, {}
    for ic in ("demo", "random"):
        where = f"default-{ic}"
        evs = {a: r.evaluations[where] for a, r in res.agents.items()}
        scores[ic] = {a: np.asarray(e.returns) for a, e in evs.items()}
        fails[ic] = {a: np.asarray(e.failed, dtype=bool) for a, e in evs.items()}
        rng = np.random.default_rng([SEEDS[0], zlib.crc32(where.encode())])
        draws[ic] = st.draw_resamples({a: v.shape for a, v in scores[ic].items()}, rng)
    want = st.judge_claims(st.PAPER_CLAIMS, scores, fails, resamples=draws)
    assert res.verdicts == [v.to_json() for v in want]
    table = (run["out"] / "table4.md").read_text()
    assert table.count("\n- **") == len(lines)


def test_the_same_config_gives_the_same_numbers(run: dict[str, Any]) -> None:
    logs: list[str] = []
    again = cmp.compare("stationkeep", "quick", run["out"], seeds=SEEDS, progress=False,
                        preset_override=TINY, process_backends=False,
                        log=logs.append)  # fmt: skip
    assert not [m for m in logs if "kept" not in m]  # every part reused
    assert again.stats == run["res"].stats and again.verdicts == run["res"].verdicts
    assert again.agents == run["res"].agents


def test_report_shows_intervals_verdicts_and_figures(run: dict[str, Any]) -> None:
    from opsrl.report import write_report

    page = write_report(run["out"]).read_text()
    for fid in ("fig9", "profile-random", "improvement-random", "profile-demo"):
        assert f'<img id="{fid}"' in page
    assert page.count('<li class="verdict"') == len(st.PAPER_CLAIMS)
    ev = run["res"].agents["PPO"].evaluations[WHERE]
    assert f'data-lo="{ev.statistics.mean.lo!r}"' in page and 'data-seeds="2"' in page


def test_old_single_seed_directories(tmp_path: Path) -> None:
    """An opsrl-compare/1 results.json is read (no intervals, no verdicts: the old table); a
    compare into such a directory moves its files aside, says so once, and recomputes."""
    doc = json.loads((DATA / "demo_results.json").read_text())
    old = CompareResult.from_json(doc)
    assert old.seeds == [0] and old.verdicts == [] and old.stats == {}
    assert old.table4().to_markdown() == (DATA / "demo_table4.md").read_text()
    assert old.to_json() == doc
    out = tmp_path / "old"
    (out / "parts").mkdir(parents=True)
    (out / "compare.json").write_text(json.dumps({"schema": "opsrl-compare/1", "task": "leo"}))
    (out / "parts" / "ga.json").write_text("{}")
    settings = {"schema": cmp.SCHEMA, "task": "leo"}
    logs: list[str] = []
    cmp._claim_out(out, settings, logs.append)
    assert len(logs) == 1 and "opsrl-compare/1" in logs[0] and "recomputing" in logs[0]
    kept = out / cmp.OLD_SCHEMA_DIR
    assert (kept / "parts" / "ga.json").read_text() == "{}"  # kept, not reused
    assert sorted(p.name for p in out.iterdir()) == ["compare.json", cmp.OLD_SCHEMA_DIR]
    assert json.loads((out / "compare.json").read_text()) == settings
    with pytest.raises(ConfigError, match="schema"):
        CompareResult.from_json({**doc, "schema": "opsrl-compare/9"})


def test_seed_options(tmp_path: Path) -> None:
    from opsrl.cli import main

    assert cmp._seed_list(0, None, TINY) == [0, 1]
    assert cmp._seed_list(7, None, Preset(1, 1, seeds=3)) == [7, 8, 9]
    assert cmp._seed_list(0, [5], TINY) == [5]
    with pytest.raises(ConfigError, match="seeds"):
        cmp._seed_list(0, [1, 1], TINY)
    argv = ["compare", "--task", "leo", "--out", str(tmp_path / "x")]
    assert main([*argv, "--seed", "1", "--seeds", "0-4"]) == 2
    assert main([*argv, "--seeds", "a-b"]) == 2
    assert not (tmp_path / "x").exists()
    assert cmp.preset_for("leo", "quick").seeds == 5
    assert cmp.preset_for("leo", "paper").seeds == 10


def test_a_hold_out_eval_seed_reaches_every_evaluation_and_is_part_of_the_settings(
    run: dict[str, Any], tmp_path: Path
) -> None:
    # the directory of the run fixture was evaluated from EVAL_SEED: another first seed is
    # another study, refused by name before any work
    with pytest.raises(ConfigError, match="other settings"):
        cmp.compare("stationkeep", "quick", run["out"], seeds=SEEDS, progress=False,
                    preset_override=TINY, process_backends=False, log=lambda _m: None,
                    eval_seed=5000)  # fmt: skip
    real = cmp.evaluate
    seeds: set[tuple[str, int]] = set()

    def recording(policy: Any, task: str, **kw: Any) -> Any:
        seeds.add((kw["ic"], kw["seed"]))
        return real(policy, task, **kw)

    cmp.evaluate = recording  # type: ignore[assignment]
    tiny = Preset(ppo_timesteps=2048, ga_generations=1, ga_noise_seeds=2, episodes=3, seeds=1)
    try:
        res = cmp.compare("stationkeep", "quick", tmp_path / "hold", seeds=[7], progress=False,
                          preset_override=tiny, process_backends=False, log=lambda _m: None,
                          eval_seed=5000)  # fmt: skip
    finally:
        cmp.evaluate = real  # type: ignore[assignment]
    assert seeds == {("demo", 5000), ("random", 5000)}
    assert res.eval_seed == 5000
    assert json.loads((tmp_path / "hold" / "compare.json").read_text())["eval_seed"] == 5000
    # the heuristic's random-IC row is evaluate() from seed 5000 on three ICs
    from opsrl.agents.policy import baseline_policy
    from opsrl.tasks.base import get_task

    heuristic = baseline_policy("heuristic", get_task("stationkeep").n_modes, task="stationkeep")
    want = real(heuristic, "stationkeep", episodes=3, ic="random", seed=5000)
    got = res.agents["heuristic"].evaluations[WHERE]
    assert got.returns is not None and got.returns[0] == pytest.approx(list(want.returns))


def test_learning_parts_in_worker_processes_equal_the_parts_trained_here(
    run: dict[str, Any], tmp_path: Path
) -> None:
    # the fixture's compare trained PPO, shielded PPO and the GA's seeds as jobs in worker
    # processes (two CPUs); one worker trains them one after another in this process
    res: CompareResult = run["res"]
    assert (run["out"] / "parts" / "train-ppo.json").is_file()
    here = cmp.compare("stationkeep", "quick", tmp_path / "here", seeds=SEEDS, progress=False,
                       preset_override=TINY, process_backends=False, log=lambda _m: None,
                       workers=1)  # fmt: skip
    for name, agent in res.agents.items():
        for where, ev in agent.evaluations.items():
            assert here.agents[name].evaluations[where].returns == ev.returns, (name, where)
    for s in SEEDS:
        a = json.loads((run["out"] / "parts" / f"ga-s{s}.json").read_text())
        b = json.loads((tmp_path / "here" / "parts" / f"ga-s{s}.json").read_text())
        assert a["fitness"] == b["fitness"] and a["history"] == b["history"]
