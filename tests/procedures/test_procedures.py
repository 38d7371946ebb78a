"""Operations procedures (paper Fig. 5): plan, export, re-verify; limits from Table 1."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from opsrl.cli import main
from opsrl.procedures import procedure, verify
from opsrl.procedures.limits import task_limits
from opsrl.procedures.plan import horizon_decisions, plan, policy_named
from opsrl.tasks.base import ConfigError, get_task

LOW_BATTERY = {
    "schema": "opsrl-start/1",
    "task": "leo",
    "epoch_utc": "2021-05-04T07:47:48.965",
    "orbit": {
        "sma_km": 6871.0,
        "ecc": 1e-4,
        "inc_deg": 45.0,
        "raan_deg": 45.0,
        "argp_deg": 0.0,
        "true_anomaly_deg": 0.0,
    },
    "attitude_mrp": [0.0, 0.0, 0.0],
    "body_rate_rad_s": [0.0, 0.0, 0.0],
    "wheel_speed_rpm": [400.0, 400.0, 400.0],
    "stored_charge_wh": 6.0,
}


@pytest.fixture(scope="module")
def shielded_plan():
    """The heuristic behind the LEO shield, 3 orbits from a 6 W h battery (surrogate)."""
    spec = policy_named("heuristic", "leo", shield_lambda=1.0)
    start = Path(__file__).parent / "_low.json"
    start.write_text(json.dumps(LOW_BATTERY))
    try:
        return plan(spec, str(start), "3orbits")
    finally:
        start.unlink()


def _write(tmp_path, doc, name="p.json"):
    p = tmp_path / name
    p.write_text(json.dumps(doc))
    return p


def test_limits_are_table_1_read_from_the_abstraction():
    got = {(x.key, x.kind, x.side): x.value for x in task_limits(get_task("leo"))}
    assert got == {
        ("omega_BN_norm_rad_s", "operational", "upper"): 0.05,  # safety: N/A
        ("wheel_speed_max_rpm", "operational", "upper"): 1000.0,
        ("wheel_speed_max_rpm", "safety", "upper"): 1500.0,
        ("stored_charge_wh", "operational", "lower"): 5.0,
        ("stored_charge_wh", "safety", "lower"): 0.0,
    }
    sk = {(x.key, x.kind): x.value for x in task_limits(get_task("stationkeep"))}
    assert sk == {
        ("control_error_km", "operational"): 40.0,
        ("control_error_km", "safety"): 80.0,
        ("sigma_pos_km", "operational"): 4.0,
    }
    lim = next(x for x in task_limits(get_task("leo")) if x.name == "stored_charge_wh.safety.lower")
    assert lim.crossed([0.0, 1e-9]).tolist() == [True, False]  # on the threshold: failure
    assert lim.margin(3.0) == 3.0


def test_horizon_in_orbits():
    p = get_task("leo").params_type.nominal()
    # T = 2 pi sqrt(a^3 / mu) = 5667.8 s at a = 6871 km; 3 T / 180 s = 94.46 -> 95
    assert horizon_decisions("3orbits", p) == math.ceil(3 * p.orbit_period_s / 180.0) == 95
    assert horizon_decisions(7, p) == 7
    for bad in ("0", "x orbits", "-1orbits", "10000000"):
        with pytest.raises(ConfigError, match="horizon"):
            horizon_decisions(bad, p)


def test_shielded_plan_times_margins_and_clean_replay(shielded_plan):
    doc = shielded_plan
    procedure.check(doc, "plan")  # valid against the published schema
    dec = doc["decisions"]
    assert len(dec) == 95
    assert dec[0]["utc_start"] == "2021-05-04T07:47:48.965Z"
    assert dec[0]["utc_end"] == "2021-05-04T07:50:48.965Z"  # 180 s decisions
    assert dec[94]["utc_end"] == "2021-05-04T12:32:48.965Z"  # 95 x 180 s = 4 h 45 min
    d = dec[10]
    assert d["margins"]["wheel_speed_max_rpm.safety.upper"] == pytest.approx(
        1500.0 - d["predicted"]["wheel_speed_max_rpm"]
    )
    assert d["margins"]["stored_charge_wh.operational.lower"] == pytest.approx(
        d["predicted"]["stored_charge_wh"] - 5.0
    )
    s = doc["summary"]
    assert s["mission_mode"] == "science"
    assert s["time_in_mission_h"] == pytest.approx(sum(x["mode"] == "science" for x in dec) * 0.05)
    assert 0 < s["fraction_in_mission"] < 1  # it charges from 6 W h
    v, _ = verify.replay(doc)
    assert not v.safety_crossed and v.failure == "" and v.decisions == 95
    assert all(abs(x) < 1e-12 for x in v.differences.values())  # same model, same numbers


def test_unsafe_hand_edited_timeline_is_caught_naming_decision_and_limit(
    shielded_plan, tmp_path, capsys
):
    doc = json.loads(json.dumps(shielded_plan))
    for d in doc["decisions"]:
        d["mode"] = "science"  # science through every eclipse from a 6 W h battery
    v, tr = verify.replay(doc)
    assert v.failure == "battery_empty" and v.safety_crossed
    hit = {c.limit: c for c in v.crossings}
    c = hit["stored_charge_wh.safety.lower"]
    assert tr.summary["stored_charge_wh"][c.decision + 1] <= 0.0
    assert tr.summary["stored_charge_wh"][c.decision] > 0.0  # the first decision that crosses
    op = hit["stored_charge_wh.operational.lower"]
    assert op.decision < c.decision
    path = _write(tmp_path, doc)
    assert main(["verify-procedure", str(path)]) == 1
    out = capsys.readouterr().out
    assert f"CROSSED safety limit stored_charge_wh.safety.lower at decision {c.decision}" in out
    assert "verdict: SAFETY LIMIT CROSSED" in out


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda d: d["decisions"][3].__setitem__("mode", 5), "decisions[3].mode"),
        (lambda d: d["decisions"][2].__setitem__("mode", "nap"), "decisions[2].mode"),
        (lambda d: d.pop("start"), "$"),
        (lambda d: d.__setitem__("schema", "opsrl-procedure/9"), "schema"),
        (lambda d: d["decisions"][1].__setitem__("index", 7), "decisions[1].index"),
        (lambda d: d["start"].__setitem__("stored_charge_wh", "full"), "start.stored_charge_wh"),
        (lambda d: d["start"].__setitem__("stored_charge_wh", 0.0), "start.stored_charge_wh"),
        (lambda d: d["start"]["orbit"].pop("ecc"), "start.orbit"),
    ],
)
def test_schema_violations_name_the_field(shielded_plan, tmp_path, capsys, edit, field):
    doc = json.loads(json.dumps(shielded_plan))
    edit(doc)
    path = _write(tmp_path, doc)
    with pytest.raises(ConfigError) as e:
        doc2, _, _ = procedure.load(path)
        verify.replay(doc2)
    assert field in e.value.field
    assert main(["verify-procedure", str(path)]) == 2
    assert field in capsys.readouterr().err


def test_bad_files_are_one_message(tmp_path, monkeypatch):
    (tmp_path / "bin.json").write_bytes(b"\0\1")
    (tmp_path / "bad.json").write_text("{")
    for name, why in (("bin.json", "binary"), ("bad.json", "not valid JSON"), ("no", "not found")):
        with pytest.raises(ConfigError, match=why):
            procedure.load(tmp_path / name)
    (tmp_path / "big.json").write_text("[1, 2]")
    monkeypatch.setattr(procedure, "MAX_PROCEDURE_BYTES", 5)
    with pytest.raises(ConfigError, match="6 bytes: larger than 5"):
        procedure.load(tmp_path / "big.json")


def test_start_state_file_errors_name_the_field(tmp_path, capsys):
    bad = dict(LOW_BATTERY, wheel_speed_rpm=[400.0, 400.0])
    p = _write(tmp_path, bad, "start.json")
    argv = ["plan", "--policy", "heuristic", "--task", "leo", "--start", str(p)]
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    assert "wheel_speed_rpm" in capsys.readouterr().err
    p = _write(tmp_path, dict(LOW_BATTERY, attitude_mrp=[0.9, 0.9, 0.0]), "start.json")
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    assert "attitude_mrp" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # nothing written


def test_plan_cli_writes_the_directory_and_follows_run_directory_rules(tmp_path, capsys):
    out = tmp_path / "proc"
    argv = ["plan", "--policy", "heuristic", "--shield", "--task", "leo", "--horizon", "6"]
    assert main([*argv, "--out", str(out)]) == 0
    assert "time in science" in capsys.readouterr().out
    names = {p.name for p in out.iterdir()}
    assert {"procedure.json", "procedure.csv", "timeline.png", "summary.txt"} <= names
    rows = (out / "procedure.csv").read_text().splitlines()
    assert len(rows) == 7 and rows[0].startswith("index,utc_start,utc_end,mode,proposed")
    assert main([*argv, "--out", str(out)]) == 2  # exists: --force needed
    assert main([*argv, "--out", str(out), "--force"]) == 0
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep")
    assert main([*argv, "--out", str(foreign), "--force"]) == 2
    assert (foreign / "notes.txt").read_text() == "keep"
    assert main(["verify-procedure", str(out / "procedure.json")]) == 0


def test_stationkeeping_plans_and_replays_the_same_way():
    spec = policy_named("heuristic", "stationkeep", shield_lambda=1.0)
    doc = plan(spec, "demo", 30)
    assert doc["decisions"][0]["utc_start"] == "2000-01-01T12:00:00.000Z"
    assert "control_error_km.safety.upper" in doc["decisions"][0]["margins"]
    v, _ = verify.replay(doc)
    assert not v.safety_crossed
    assert all(abs(x) < 1e-9 for x in v.differences.values())  # same noise: same numbers


def test_clopper_pearson_matches_hand_computed_values():
    # k = 0: upper = 1 - (alpha/2)^(1/n); k = n: lower = (alpha/2)^(1/n)
    assert verify.clopper_pearson(0, 50) == (0.0, pytest.approx(1 - 0.025 ** (1 / 50)))
    assert verify.clopper_pearson(50, 50) == (pytest.approx(0.025 ** (1 / 50)), 1.0)
    # n = 1, k = 1 ... and 5 / 50: the tabulated exact interval [0.0333, 0.2181]
    lo, hi = verify.clopper_pearson(5, 50)
    assert lo == pytest.approx(0.03327, abs=5e-5) and hi == pytest.approx(0.21813, abs=5e-5)


def test_dispersions_give_clopper_pearson_intervals(shielded_plan):
    task = get_task("leo")
    ranges = verify.parse_dispersions("mass_kg=300:360,load_w=4:6", task)
    assert ranges == {"mass_kg": (300.0, 360.0), "load_w": (4.0, 6.0)}
    unsafe = json.loads(json.dumps(shielded_plan))
    for d in unsafe["decisions"]:
        d["mode"] = "science"
    res = verify.disperse(unsafe, ranges, 4, seed=1)
    assert all(300 <= s["mass_kg"] <= 360 and 4 <= s["load_w"] <= 6 for s in res.samples)
    rows = {r["limit"]: r for r in res.table()}
    r = rows["stored_charge_wh.safety.lower"]
    assert (r["k"], r["n"]) == (4, 4)
    assert r["lo"] == pytest.approx(0.025**0.25) and r["hi"] == 1.0
    w = rows["wheel_speed_max_rpm.safety.upper"]
    assert w["k"] == 0 and w["hi"] == pytest.approx(1 - 0.025**0.25)
    for text, field in (
        ("mass=1:2", "dispersions.mass"),
        ("mass_kg=360:300", "dispersions.mass_kg"),
        ("mass_kg=a:b", "dispersions.mass_kg"),
        ("n_decisions=1:2", "dispersions.n_decisions"),
        ("mass_kg=-5:3", "mass_kg"),
        ("mass_kg", "dispersions"),
    ):
        with pytest.raises(ConfigError) as e:
            verify.parse_dispersions(text, task)
        assert field in e.value.field


def test_dispersion_cli_reports_per_limit_probabilities(shielded_plan, tmp_path, capsys):
    path = _write(tmp_path, shielded_plan)
    argv = ["verify-procedure", str(path), "--dispersions", "load_w=4:6", "--samples", "3"]
    assert main([*argv, "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "95 % Clopper-Pearson" in out and "stored_charge_wh.safety.lower" in out
    assert main([*argv, "--dispersions", "load_w=6:4"]) == 2
    assert np.isfinite(verify.clopper_pearson(1, 3)[0])
