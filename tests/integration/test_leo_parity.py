"""Surrogate vs Basilisk parity on fixed mode sequences over one orbit (issue targets).

Both backends run the same open-loop sequences from the demonstration IC and two random ICs
(32 decisions, one orbit). Stated tolerances, worst over ICs and decisions:

* episode reward (paper Eq. 18) within 1e-3;
* stored charge within 0.1 W h;
* wheel-speed magnitude |Omega| (the observation of paper Eq. 19) within 10 % of Basilisk's
  (floored at 100 rpm); the wheel-speed *vector* within 10 % after science decisions (nadir
  fixes the attitude, so the axes are comparable) and within 15 % after sun pointing, where
  the roll about the panel normal is path dependent (issue 10: since the slew is stepped per
  FSW period until it settles, the measured worst is ~10 %);
* the nadir attitude error after science decisions within 5e-3 (both settle below it).

The recorded gap table (``opsrl gap leo --corners --markdown``, its figures in
``bench/results/leo_gap.json``, which the docs' Benchmarks page renders) is a tolerance too:
at nominal and at the 200 kg / 7 W corner, the same 20 held-out ICs must give, per policy and
quantity, a median, 90th percentile and maximum no larger than the table's (plus half a unit
of its last printed digit). The figures are deterministic, so this fails on any regression
that moves one of them, and a model fix that improves them should update the file.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("Basilisk")

from opsrl.tasks.leo import gap
from opsrl.tasks.leo import surrogate as sur
from opsrl.tasks.leo.params import LEOParams

pytestmark = pytest.mark.basilisk

SEQUENCES = {
    "science": [0],
    "alternating": [0, 1],
    "desat_block": [0, 0, 0, 0, 2, 2, 1, 1],
}
N_ORBIT = 32


@pytest.fixture(scope="module")
def runs():
    p = LEOParams()
    consts = sur.SurrogateConstants.load()
    rng = np.random.default_rng(11)
    ics = [p.demonstration_ic()] + [p.replace(ic="random").sample(rng) for _ in range(2)]
    out = {}
    for name, seq in SEQUENCES.items():
        pol = gap.sequence_policy(seq)
        rows_s = gap.rollout_surrogate(p, ics, pol, N_ORBIT, consts)
        rows_b = [gap.rollout_basilisk(p, ic, pol, N_ORBIT) for ic in ics]
        out[name] = list(zip(rows_s, rows_b, strict=True))
    return out


@pytest.mark.parametrize("name", list(SEQUENCES))
def test_reward_and_battery(runs, name) -> None:
    for rs, rb in runs[name]:
        assert len(rs) == len(rb) == N_ORBIT + 1
        assert abs(sum(r["reward"] for r in rs) - sum(r["reward"] for r in rb)) <= 1e-3
        for a, b in zip(rs, rb, strict=True):
            assert abs(a["stored_charge_wh"] - b["stored_charge_wh"]) <= 0.1
            assert a["failure"] == b["failure"]


@pytest.mark.parametrize("name", list(SEQUENCES))
def test_wheels_and_attitude(runs, name) -> None:
    for rs, rb in runs[name]:
        dumped = False
        for a, b in zip(rs[1:], rb[1:], strict=True):
            dumped |= a["mode"] == 2
            ws, wb = np.array(a["wheel_speed_rpm"]), np.array(b["wheel_speed_rpm"])
            ref = max(np.linalg.norm(wb), gap.WHEEL_FLOOR_RPM)
            norm_bound = 0.10
            assert abs(np.linalg.norm(ws) - np.linalg.norm(wb)) <= norm_bound * ref
            bound = 0.10 if a["mode"] == 0 and not dumped else 0.15
            assert np.linalg.norm(ws - wb) <= bound * ref, (a["mode"], ws, wb)
            if a["mode"] == 0:
                assert a["sigma_nadir_norm"] < 5e-3 and b["sigma_nadir_norm"] < 5e-3


GAP_FILE = Path(__file__).resolve().parents[2] / "bench" / "results" / "leo_gap.json"
GAP_COLUMNS = (  # quantity, half a unit of the printed last digit
    ("reward_diff", 5e-5),
    ("battery_err_wh", 5e-4),
    ("wheel_err_pct", 0.05),
    ("wheel_max_err_pct", 0.05),
    ("wheel_norm_err_pct", 0.05),
)


def recorded_gap_table() -> dict[tuple[str, str], dict[str, dict[str, float]]]:
    """(case label, policy) -> {quantity: {"median", "p90", "max"}} as the table prints them."""
    doc = json.loads(GAP_FILE.read_text())
    table = {}
    for res in doc["results"]:
        for name, dist in res["distribution"].items():
            table[(gap.case_label(res["params"]), name)] = {
                q: {st: float(dist["orbit"][q][st]) for st in gap.STATS} for q, _ in GAP_COLUMNS
            }
    return table


def test_recorded_gap_table_is_complete() -> None:
    table = recorded_gap_table()
    cases = {gap.case_label({"mass_kg": 330.0, "load_w": 5.0})} | {
        gap.case_label(c) for c in gap.TABLE5_CORNERS
    }
    assert {c for c, _ in table} == cases
    assert {p for _, p in table} == set(gap.default_policies())


def exceedances(res: dict, table: dict) -> list[tuple]:
    """(policy, quantity, statistic, measured, recorded) wherever a measurement exceeds it."""
    label = gap.case_label(res["params"])
    out = []
    for name, dist in res["distribution"].items():
        for q, half_unit in GAP_COLUMNS:
            for st in gap.STATS:
                got, bound = dist["orbit"][q][st], table[(label, name)][q][st]
                if not got <= bound + half_unit:
                    out.append((name, q, st, got, bound))
    return out


# the corner case is slow (~60 s); the default run keeps the nominal case, the same guard
@pytest.mark.parametrize(
    "changes", [{}, pytest.param({"mass_kg": 200.0, "load_w": 7.0}, marks=pytest.mark.slow)]
)
def test_held_out_gap_within_recorded_table(changes) -> None:
    p = LEOParams().replace(**changes)
    res = gap.measure_gap(p, n_random=20, seed=gap.HELD_OUT_SEED, jobs=2)
    assert res["n_ics"] == 20
    assert exceedances(res, recorded_gap_table()) == []
    assert all(r["orbit"]["failure_agrees"] == 1.0 for r in res["per_run"])
