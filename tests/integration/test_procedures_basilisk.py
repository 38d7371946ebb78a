"""Procedures re-verified on Basilisk (the high-fidelity model) from the same start state."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("Basilisk")

from opsrl.cli import main
from opsrl.procedures import verify
from opsrl.procedures.plan import plan, policy_named
from opsrl.tasks.base import get_task

pytestmark = pytest.mark.basilisk


@pytest.fixture(scope="module")
def short_plan():
    """10 decisions (30 min) of the shielded heuristic, planned on the surrogate."""
    return plan(policy_named("heuristic", "leo", shield_lambda=1.0), "demo", 10)


def test_shielded_plan_verifies_clean_on_basilisk(short_plan, tmp_path, capsys):
    v, tr = verify.replay(short_plan, "basilisk")
    assert v.backend == "basilisk" and v.decisions == 10 and not v.safety_crossed
    assert tr.summary["stored_charge_wh"][0] == short_plan["initial"]["stored_charge_wh"]
    assert v.differences["stored_charge_wh"] < 0.1  # W h: issue 10's battery target
    path = tmp_path / "p.json"
    path.write_text(json.dumps(short_plan))
    assert main(["verify-procedure", str(path), "--backend", "basilisk"]) == 0
    assert "open loop on basilisk" in capsys.readouterr().out


def test_basilisk_dispersions_run_in_parallel_processes(short_plan):
    ranges = verify.parse_dispersions("mass_kg=300:360,load_w=4:6", get_task("leo"))
    res = verify.disperse(short_plan, ranges, 4, seed=0, backend="basilisk", jobs=2)
    rows = {r["limit"]: r for r in res.table()}
    assert rows["stored_charge_wh.safety.lower"]["k"] == 0
    assert rows["failure"]["hi"] == pytest.approx(1 - 0.025**0.25)
