"""Table 4's one data model: the Markdown and HTML of the code before it, byte for byte.

The data files are ``make demo``'s output (LEO, quick preset, commit 6b70b20, before this
model existed): its results.json, its table4.md and report.html's Table 4, which an
``opsrl-compare/1`` reader still renders byte for byte; ``demo5_*`` are ``make demo``'s
5-seed ``opsrl-compare/2`` output (issue 20).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from opsrl.errors import ConfigError
from opsrl.results.compare import CompareResult, Evaluation, Table4, slug

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def demo() -> CompareResult:
    return CompareResult.from_json(json.loads((DATA / "demo_results.json").read_text()))


def test_results_json_round_trips_to_the_same_text(demo: CompareResult) -> None:
    text = (DATA / "demo_results.json").read_text()
    assert json.dumps(demo.to_json(), indent=1) == text  # same keys, order and numbers
    assert CompareResult.from_json(json.loads(text)) == demo


def test_read_by_attribute(demo: CompareResult) -> None:
    assert demo.task == "leo" and demo.preset == "quick" and demo.backends[0] == "surrogate"
    ev = demo.agents["shielded PPO"].evaluations["surrogate-random"]
    assert isinstance(ev, Evaluation) and ev.episodes == 100
    assert ev.intervention_rate is not None and ev.intervention_rate > 0
    assert demo.agents["PPO"].evaluations["surrogate-random"].intervention_rate is None
    assert demo.paper_table4["PPO"] == (0.8024, 0.7624)
    assert demo.fig9.ratio.reached is True and demo.fig9.curve("PPO") is demo.fig9.ppo


def test_markdown_is_the_old_table4_md(demo: CompareResult) -> None:
    assert demo.table4().to_markdown() == (DATA / "demo_table4.md").read_text()


def test_html_is_the_old_report_table(demo: CompareResult) -> None:
    assert demo.table4().to_html() == (DATA / "demo_table4.html").read_text()


def test_one_model_for_both(demo: CompareResult) -> None:
    """Every cell's numbers come from the model: change one, both renderings follow."""
    t = demo.table4()
    assert isinstance(t, Table4) and [r.agent for r in t.rows] == list(demo.agents)
    row = t.rows[0]
    cell = row.cells[1]  # surrogate, random ICs
    assert cell is not None and cell.key == "surrogate-random"
    ev = demo.agents[row.agent].evaluations["surrogate-random"]
    assert (cell.mean, cell.std, cell.episodes) == (ev.mean, ev.std, ev.episodes)
    assert f"{cell.mean:.4f} +/- {cell.std:.4f}" in t.to_markdown()
    assert f'data-mean="{cell.mean!r}">{cell.mean:.4f} &plusmn; {cell.std:.4f}' in t.to_html()


def test_missing_cells_and_ratio() -> None:
    """An agent not evaluated on a backend shows n/a; no ratio, no Fig. 9 line."""
    doc = json.loads((DATA / "demo_results.json").read_text())
    del doc["agents"]["random"]["evaluations"]["basilisk-demo"]
    doc["fig9"]["ratio"] = {"ga_best": 0.5, "ga_interactions_to_best": 10.0, "ratio": None,
                            "note": "no PPO curve"}  # fmt: skip
    t = CompareResult.from_json(doc).table4()
    md, page = t.to_markdown(), t.to_html()
    assert md.splitlines()[-1].startswith("| random | 0.3324 +/- 0.0216 | 0.3324 +/- 0.0216 | n/a")
    assert "Fig. 9" not in md
    assert page.count("<td>n/a</td>") == 1
    assert CompareResult.from_json(doc).to_json()["fig9"]["ratio"] == doc["fig9"]["ratio"]


def test_a_document_without_agents_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="agents"):
        CompareResult.from_json({"task": "leo", "preset": "quick", "backends": ["surrogate"]})


def test_slug() -> None:
    assert slug("shielded GA timeline") == "shielded-ga-timeline"
    assert slug("PPO behind robust.json") == "ppo-behind-robust-json"


# -- opsrl-compare/2: make demo over 5 seeds (issue 20) -----------------------------------


@pytest.fixture(scope="module")
def demo5() -> CompareResult:
    """``make demo``'s 5-seed output (2026-12-21, jax trainer): results.json and table4.md."""
    return CompareResult.from_json(json.loads((DATA / "demo5_results.json").read_text()))


def test_v2_round_trips_and_renders_as_written(demo5: CompareResult) -> None:
    text = (DATA / "demo5_results.json").read_text()
    assert demo5.schema == "opsrl-compare/2" and json.dumps(demo5.to_json(), indent=1) == text
    assert demo5.table4().to_markdown() == (DATA / "demo5_table4.md").read_text()
    assert demo5.table4().to_html() == (DATA / "demo5_table4.html").read_text()


def test_v2_keeps_the_single_seed_numbers_where_they_apply(
    demo: CompareResult, demo5: CompareResult
) -> None:
    """The deterministic baselines and the GA's seed 0 are the one-seed result's numbers."""
    for name in ("heuristic", "random"):
        for key in ("surrogate-demo", "surrogate-random"):
            old, new = demo.agents[name].evaluations[key], demo5.agents[name].evaluations[key]
            assert (new.mean, new.std, new.n_seeds) == (old.mean, old.std, 1)
    ga_old = demo.agents["GA timeline"].evaluations["surrogate-random"]
    ga_new = demo5.agents["GA timeline"].evaluations["surrogate-random"]
    assert ga_new.seeds == [0, 1] and ga_new.returns is not None
    assert np.mean(ga_new.returns[0]) == pytest.approx(ga_old.mean, abs=1e-12)
    assert demo5.fig9.ga.best_so_far == demo.fig9.ga.best_so_far  # GA seed 0's curve
    # every agent met the same 100 ICs; 5 training seeds behind PPO, 2 behind the GA
    for name, row in demo5.agents.items():
        ev = row.evaluations["surrogate-random"]
        assert ev.returns is not None and {len(r) for r in ev.returns} == {100}
        assert ev.n_seeds == {"PPO": 5, "shielded PPO": 5, "heuristic": 1, "random": 1}.get(name, 2)
    stats = demo5.agents["shielded PPO"].evaluations["surrogate-random"].statistics
    assert stats is not None and stats.failures == 0 and stats.episodes == 500
    assert stats.failure_ci is not None and stats.failure_ci[1] == pytest.approx(
        1 - 0.025 ** (1 / 500)
    )
    words = [v.word for v in demo5.verdict_lines()]
    assert words == ["inconclusive", "inconclusive", "inconclusive", "reproduced",
                     "inconclusive", "not reproduced", "reproduced", "reproduced"]  # fmt: skip
