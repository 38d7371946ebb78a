"""Table 4's statistics against hand computations and scipy: IQM, paired bootstrap, P(X > Y)."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from matplotlib.figure import Figure
from scipy import stats as sps

from opsrl.errors import ConfigError
from opsrl.studies import stats as st
from opsrl.studies.stats import Claim, Estimate, Interval


def test_mean_and_iqm_by_hand_on_a_2x4_array() -> None:
    a = np.array([[1.0, 2.0, 3.0, 100.0], [4.0, 5.0, 6.0, -50.0]])
    # sorted: -50 1 2 3 | 4 5 6 100 -> cut 2 from each end, keep 2 3 4 5
    assert st.interquartile_mean(a) == pytest.approx(3.5)
    assert st.mean_score(a) == pytest.approx(71.0 / 8.0)


@pytest.mark.parametrize("shape", [(2, 4), (3, 3), (1, 7), (5, 10), (1, 1)])
def test_iqm_is_scipy_trim_mean_as_rliable_uses_it(shape: tuple[int, int]) -> None:
    a = np.random.default_rng(3).normal(size=shape)
    assert st.interquartile_mean(a) == pytest.approx(sps.trim_mean(a, 0.25, axis=None), abs=1e-15)


def test_iqm_of_nine_scores_keeps_the_middle_five() -> None:
    a = np.arange(9.0).reshape(3, 3)  # floor(0.25 * 9) = 2 cut from each end: 2..6
    assert st.interquartile_mean(a) == pytest.approx(4.0)


def test_seed_spread_and_improvement_pairs() -> None:
    a = np.array([[1.0, 3.0], [2.0, 4.0], [6.0, 6.0]])  # per-seed means 2, 3, 6
    assert st.seed_spread(a) == pytest.approx(
        np.sqrt(((2 - 11 / 3) ** 2 + (3 - 11 / 3) ** 2 + (6 - 11 / 3) ** 2) / 2)
    )
    assert st.seed_spread(a[:1]) == 0.0
    agents = ["heuristic", "GA timeline", "PPO", "shielded PPO"]
    assert st.improvement_pairs(agents) == [
        ("GA timeline", "heuristic"),
        ("PPO", "heuristic"),
        ("shielded PPO", "heuristic"),
        ("shielded PPO", "PPO"),
    ]
    assert st.improvement_pairs(["PPO", "random"]) == []


def test_probability_of_improvement_by_hand_with_ties() -> None:
    x = np.array([[1.0, 2.0, 3.0], [0.0, 5.0, 3.0]])
    y1 = np.array([[1.0, 1.0, 4.0]])
    # IC 0: 1 vs 1 tie (1/2), 0 vs 1 (0); IC 1: 2>1, 5>1; IC 2: 3<4, 3<4 -> 2.5 / 6
    assert st.probability_of_improvement(x, y1) == pytest.approx(2.5 / 6.0)
    y2 = np.array([[1.0, 1.0, 4.0], [0.0, 6.0, 3.0]])
    # IC 0: (1,1) .5 (1,0) 1 (0,1) 0 (0,0) .5 = 2; IC 1: 1+0+1+0 = 2; IC 2: 0+.5+0+.5 = 1
    assert st.probability_of_improvement(x, y2) == pytest.approx(5.0 / 12.0)
    assert st.probability_of_improvement(y2, x) == pytest.approx(7.0 / 12.0)
    assert st.probability_of_improvement(x, x) == pytest.approx(0.5)


def test_probability_of_improvement_is_rliables_mann_whitney_with_ics_as_tasks() -> None:
    rng = np.random.default_rng(0)
    x = np.round(rng.normal(size=(4, 6)), 1)  # rounded so that ties occur
    y = np.round(rng.normal(size=(3, 6)), 1)
    per_ic = [
        sps.mannwhitneyu(x[:, j], y[:, j], alternative="greater").statistic / (4 * 3)
        for j in range(6)
    ]
    assert st.probability_of_improvement(x, y) == pytest.approx(np.mean(per_ic))


def test_bootstrap_interval_of_a_constant_array_is_a_point() -> None:
    scores = {"a": np.full((3, 5), 0.7), "h": np.full((1, 5), 0.2)}
    for stat in ("mean", "iqm"):
        est = st.bootstrap_estimates(scores, stat, np.random.default_rng(1), n_boot=500)
        for name, level in (("a", 0.7), ("h", 0.2)):
            e = est[name]
            assert e.interval.lo == e.interval.hi  # a point: every replicate the same
            assert e.value == pytest.approx(level) and e.interval.lo == pytest.approx(level)


def test_replicate_distribution_of_two_ics_is_binomial() -> None:
    # one seed, ICs worth 0 and 1: a replicate's mean is 0, 1/2, 1 with probability 1/4, 1/2, 1/4
    rng = np.random.default_rng(7)
    rs = st.draw_resamples({"a": (1, 2)}, rng, n_boot=40_000)
    means = rs.take("a", np.array([[0.0, 1.0]]), slice(None)).mean(axis=(1, 2))
    freq = [np.mean(means == v) for v in (0.0, 0.5, 1.0)]
    assert freq == pytest.approx([0.25, 0.5, 0.25], abs=0.01)
    est = st.bootstrap_estimates({"a": [[0.0, 1.0]]}, "mean", resamples=rs)["a"]
    assert est == Estimate(0.5, Interval(0.0, 1.0))
    # seeds: two rows, one IC: the same distribution over the rows
    rs2 = st.draw_resamples({"a": (2, 1)}, rng, n_boot=40_000)
    m2 = rs2.take("a", np.array([[0.0], [1.0]]), slice(None)).mean(axis=(1, 2))
    assert [np.mean(m2 == v) for v in (0.0, 0.5, 1.0)] == pytest.approx([0.25, 0.5, 0.25], abs=0.01)


def test_resampling_shares_the_ic_columns_and_draws_seeds_per_agent() -> None:
    rs = st.draw_resamples({"b": (4, 6), "a": (4, 6), "h": (1, 6)}, np.random.default_rng(2), 300)
    assert rs.ic.shape == (300, 6) and rs.n_boot == 300
    assert rs.seeds["a"].shape == (300, 4) and not np.array_equal(rs.seeds["a"], rs.seeds["b"])
    assert np.all(rs.seeds["h"] == 0)
    h = np.arange(6.0)[None, :] * 10.0
    # deterministic agents of one row: X = Y + 1 stays X = Y + 1 in every replicate
    np.testing.assert_array_equal(
        rs.take("h", h + 1, slice(None)) - rs.take("h", h, slice(None)), 1
    )
    # the draw order is by name, not by the dict's order
    rs2 = st.draw_resamples({"a": (4, 6), "h": (1, 6), "b": (4, 6)}, np.random.default_rng(2), 300)
    np.testing.assert_array_equal(rs.seeds["b"], rs2.seeds["b"])


def test_pairing_gives_probability_one_in_every_replicate_when_x_is_y_plus_one() -> None:
    rng = np.random.default_rng(5)
    ic_level = rng.normal(0.0, 10.0, size=40)  # ICs differ far more than the gap of 1
    y = ic_level + rng.uniform(-0.4, 0.4, size=(3, 40))
    x = ic_level + 1.0 + rng.uniform(-0.4, 0.4, size=(5, 40))
    h = ic_level[None, :]
    scores = {"x": x, "y": y, "h": h, "h1": h + 1.0}
    pois = st.probabilities_of_improvement(
        scores, [("x", "y"), ("h1", "h"), ("y", "x")], np.random.default_rng(0), n_boot=2000
    )
    assert pois[("x", "y")] == Estimate(1.0, Interval(1.0, 1.0))
    assert pois[("h1", "h")] == Estimate(1.0, Interval(1.0, 1.0))
    assert pois[("y", "x")] == Estimate(0.0, Interval(0.0, 0.0))
    # what an unpaired resample would do: compare X on other ICs than Y -> far from 1
    perm = np.random.default_rng(1).permutation(40)
    assert st.probability_of_improvement(x[:, perm], y) < 0.8


def test_poi_interval_follows_the_ic_resampling() -> None:
    # one seed each; x beats y on 3 of 4 ICs: replicate P = (wins among 4 drawn ICs) / 4
    x, y = np.array([[1.0, 1.0, 1.0, 0.0]]), np.zeros((1, 4))
    rs = st.draw_resamples({"x": (1, 4), "y": (1, 4)}, np.random.default_rng(4), 20_000)
    est = st.probabilities_of_improvement({"x": x, "y": y}, [("x", "y")], resamples=rs)[("x", "y")]
    # wins ~ Binomial(4, 3/4) with ties on IC 3 worth 1/2: P = (wins + (4 - wins) / 2) / 4
    assert est.value == pytest.approx(0.875)
    assert est.interval == Interval(0.625, 1.0)  # P(wins = 0) = 1/256 < 2.5 % <= P(wins <= 1)
    reps = (rs.take("x", x, slice(None)) > 0).mean(axis=(1, 2))
    assert np.mean(reps) == pytest.approx(0.75, abs=0.01)


def test_clopper_pearson_known_values() -> None:
    fr = st.failure_rate(np.zeros((5, 20), dtype=bool))
    assert (fr.failures, fr.episodes, fr.rate) == (0, 100, 0.0)
    assert fr.interval.lo == 0.0
    assert fr.interval.hi == pytest.approx(1.0 - 0.025 ** (1.0 / 100.0), rel=1e-9)
    assert fr.interval.hi == pytest.approx(0.0362, abs=5e-5)
    f = np.zeros((1, 20), dtype=bool)
    f[0, :5] = True  # 5 of 20: exact 95 % interval 0.0866 .. 0.4910 (beta quantiles)
    fr5 = st.failure_rate(f)
    assert fr5.interval.lo == pytest.approx(sps.beta.ppf(0.025, 5, 16), rel=1e-9)
    assert fr5.interval.hi == pytest.approx(sps.beta.ppf(0.975, 6, 15), rel=1e-9)
    assert (round(fr5.interval.lo, 4), round(fr5.interval.hi, 4)) == (0.0866, 0.491)
    with pytest.raises(ConfigError, match="failures"):
        st.failure_rate(np.zeros((2, 3)))


def test_performance_profile_by_hand() -> None:
    scores = {"a": np.array([[0.1, 0.5], [0.9, 0.5]]), "c": np.full((1, 2), 0.3)}
    prof = st.performance_profile(scores, [0.0, 0.5, 1.0], np.random.default_rng(0), n_boot=400)
    assert prof["a"].fraction == (1.0, 0.25, 0.0)  # strictly above tau: only 0.9 > 0.5
    assert prof["c"].fraction == prof["c"].lo == prof["c"].hi == (1.0, 0.0, 0.0)
    assert prof["a"].lo[0] == prof["a"].hi[0] == 1.0
    assert prof["a"].lo[1] == 0.0 and prof["a"].hi[1] > 0.25


def test_improvement_verdict_thresholds() -> None:
    word = st.improvement_verdict
    assert word(Estimate(0.7, Interval(0.51, 0.9))) == "reproduced"
    assert word(Estimate(0.3, Interval(0.1, 0.49))) == "not reproduced"
    assert word(Estimate(0.6, Interval(0.5, 0.8))) == "inconclusive"
    assert word(Estimate(0.4, Interval(0.2, 0.5))) == "inconclusive"
    assert word(Estimate(0.5, Interval(0.5, 0.5))) == "inconclusive"


def _claim_data(fail_one: bool) -> tuple[dict, dict]:
    rng = np.random.default_rng(9)
    ic = rng.normal(0.7, 0.1, size=20)
    random = {
        "heuristic": ic[None, :],
        "shielded PPO": ic + 0.05 + rng.uniform(-0.01, 0.01, size=(5, 20)),
        "PPO": ic + rng.normal(0.0, 0.2, size=(5, 20)),
    }
    fails = {"shielded PPO": np.zeros((5, 20), dtype=bool)}
    if fail_one:
        fails["shielded PPO"][3, 7] = True
    return {"random": random}, {"random": fails}


def test_judge_claims_words_and_never_fails_upper_bound() -> None:
    scores, failures = _claim_data(fail_one=False)
    verdicts = st.judge_claims(st.PAPER_CLAIMS, scores, failures, np.random.default_rng(0), 1000)
    by = {(v.claim.kind, v.claim.x, v.claim.y): v for v in verdicts}
    # only claims with data: no GA, no demonstration IC set
    assert set(by) == {
        ("improvement", "shielded PPO", "heuristic"),
        ("improvement", "PPO", "heuristic"),
        ("never_fails", "shielded PPO", None),
    }
    sp = by[("improvement", "shielded PPO", "heuristic")]
    assert sp.word == "reproduced" and sp.estimate == Estimate(1.0, Interval(1.0, 1.0))
    ppo = by[("improvement", "PPO", "heuristic")]
    assert ppo.word == "inconclusive" and ppo.estimate is not None
    assert ppo.estimate.interval.straddles(0.5)
    nf = by[("never_fails", "shielded PPO", None)]
    assert nf.word == "reproduced" and nf.failure is not None
    assert nf.failure.interval.hi == pytest.approx(0.0362, abs=5e-5)
    scores, failures = _claim_data(fail_one=True)
    nf1 = st.judge_claim(st.PAPER_CLAIMS[6], scores, failures)
    assert nf1.word == "not reproduced" and nf1.failure is not None
    assert nf1.failure.failures == 1


def test_judge_claim_needs_its_agents() -> None:
    scores, failures = _claim_data(fail_one=False)
    ga = Claim("x beats GA", "improvement", "PPO", "GA timeline", "random")
    with pytest.raises(ConfigError, match="GA timeline"):
        st.judge_claim(ga, scores, failures, np.random.default_rng(0))


def test_agent_stats_and_json_round_trips() -> None:
    scores, failures = _claim_data(fail_one=True)
    out = st.agent_stats(scores["random"], failures["random"], np.random.default_rng(3), 500)
    s = out["shielded PPO"]
    assert (s.n_seeds, s.n_ics) == (5, 20)
    assert s.mean.value == pytest.approx(scores["random"]["shielded PPO"].mean())
    assert s.mean.interval.lo < s.mean.value < s.mean.interval.hi
    assert s.failure is not None and s.failure.failures == 1
    assert out["heuristic"].failure is None
    for obj in [
        *out.values(),
        *st.judge_claims(
            st.PAPER_CLAIMS,
            scores,
            failures,
            None,
            10,
            {
                "random": st.draw_resamples(
                    {k: v.shape for k, v in scores["random"].items()}, np.random.default_rng(0), 200
                )
            },
        ),
    ]:
        back = type(obj).from_json(json.loads(json.dumps(obj.to_json())))
        assert back == obj
    prof = st.performance_profile(scores["random"], [0.5, 0.7], np.random.default_rng(0), 50)
    assert st.Profile.from_json(json.loads(json.dumps(prof["PPO"].to_json()))) == prof["PPO"]


def test_fixed_seed_is_deterministic_and_another_seed_differs() -> None:
    scores, _ = _claim_data(fail_one=False)
    a = st.bootstrap_estimates(scores["random"], "iqm", np.random.default_rng(11), n_boot=300)
    b = st.bootstrap_estimates(scores["random"], "iqm", np.random.default_rng(11), n_boot=300)
    c = st.bootstrap_estimates(scores["random"], "iqm", np.random.default_rng(12), n_boot=300)
    assert a == b
    assert a["PPO"].value == c["PPO"].value and a["PPO"].interval != c["PPO"].interval


def test_bad_input_is_one_config_error() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ConfigError, match="same ICs"):
        st.bootstrap_estimates({"a": np.zeros((2, 3)), "b": np.zeros((1, 4))}, "mean", rng)
    with pytest.raises(ConfigError, match="statistic"):
        st.bootstrap_estimates({"a": np.zeros((2, 3))}, "median", rng)
    with pytest.raises(ConfigError, match="finite"):
        st.mean_score([[1.0, np.nan]])
    with pytest.raises(ConfigError, match=r"scores\['a'\]"):
        st.bootstrap_estimates({"a": np.zeros(3)}, "mean", rng)
    with pytest.raises(ConfigError, match="rng"):
        st.bootstrap_estimates({"a": np.zeros((2, 3))}, "mean")
    with pytest.raises(ConfigError, match="pairs"):
        st.probabilities_of_improvement({"a": np.zeros((2, 3))}, [("a", "b")], rng)


def test_figures_draw_profiles_and_intervals() -> None:
    scores, _ = _claim_data(fail_one=False)
    rs = st.draw_resamples(
        {k: v.shape for k, v in scores["random"].items()}, np.random.default_rng(0), 200
    )
    prof = st.performance_profile(scores["random"], np.linspace(0.3, 1.1, 30), resamples=rs)
    fig = st.profile_figure(prof, "random ICs")
    assert isinstance(fig, Figure) and len(fig.axes[0].lines) == 3
    pois = st.probabilities_of_improvement(
        scores["random"], [("PPO", "heuristic"), ("shielded PPO", "PPO")], resamples=rs
    )
    fig2 = st.improvement_figure(pois, "P(X > Y)")
    labels = [t.get_text() for t in fig2.axes[0].get_yticklabels()]
    assert labels == ["P(PPO > heuristic)", "P(shielded PPO > PPO)"]
    for f in (fig, fig2):
        buf = io.BytesIO()
        f.savefig(buf, format="png")
        assert buf.getvalue()[:8] == b"\x89PNG\r\n\x1a\n"
