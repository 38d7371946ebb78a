"""``opsrl gap leo``: bad input is one clear message and exit code 2 (issues 9 and 10), and
the distribution statistics are the ones stated (median, 90th percentile, maximum).

Every refusal happens before any rollout, so these tests need no Basilisk.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from opsrl import cli
from opsrl.tasks.leo import gap
from opsrl.tasks.leo import surrogate as sur
from opsrl.tasks.leo.params import LEOParams


def _gap(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    rc = cli.main(["gap", "leo", "--no-progress", *args])
    return rc, capsys.readouterr().err


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        ("{not json", "is not valid JSON"),
        ("[1, 2]", "must hold a JSON object"),
        ('{"constants": {"decay_scale": NaN}}', "decay_scale"),
        ('{"constants": {"decay_scale": 0.9, "decay_scael": 1.0}}', "decay_scael"),
        ('{"constants": {"torque_scale": "1"}}', "torque_scale"),
        ('{"constants": {"dump_efficiency": -1}}', "dump_efficiency"),
        ('{"constants": {}, "extra": 1}', "extra"),
    ],
)
def test_bad_calibration_file(tmp_path, capsys, content: str, needle: str) -> None:
    f = tmp_path / "cal.json"
    f.write_text(content)
    rc, err = _gap(capsys, "--calibration", str(f), "--random-ics", "1", "--steps", "1")
    assert rc == 2
    assert needle in err and str(f) in err
    assert err.count("\n") == 1  # one message, no traceback


def test_missing_calibration_file(tmp_path, capsys) -> None:
    rc, err = _gap(capsys, "--calibration", str(tmp_path / "nope.json"))
    assert rc == 2 and "cannot be read" in err


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--random-ics", "-3"], "random_ics=-3"),
        (["--random-ics", "0"], "random_ics=0"),
        (["--steps", "0"], "steps=0"),
        (["--jobs", "0"], "jobs=0"),
        (["--param", "mass=200"], "mass='200': unknown parameter"),
        (["--param", "mass_kg"], "expected NAME=VALUE"),
        (["--param", "mass_kg=heavy"], "mass_kg='heavy': not a valid float"),
        (["--param", "mass_kg=nan"], "mass_kg=nan: must be a finite number"),
        (["--param", "mass_kg=-200"], "mass_kg=-200.0: must be > 0"),
        (["--param", "n_decisions=1.5"], "n_decisions='1.5': not a valid int"),
        (["--param", "gravity_gradient=maybe"], "gravity_gradient='maybe'"),
        (["--param", "wheel_init_speed_max_rpm=3500"], "starts beyond the failure limit"),
        (["--param", "demo=1"], "demo='1': unknown parameter"),
    ],
)
def test_bad_options(capsys, args: list[str], needle: str) -> None:
    rc, err = _gap(capsys, *args)
    assert rc == 2, err
    assert needle in err
    assert err.count("\n") == 1


def test_valid_calibration_and_params_parse(tmp_path) -> None:
    f = tmp_path / "cal.json"
    f.write_text(json.dumps({"constants": {"decay_scale": 0.5}, "report": {"x": 1}}))
    c = gap.load_constants(f)
    assert c == sur.SurrogateConstants(decay_scale=0.5)
    assert gap.load_constants(None) == sur.SurrogateConstants.load()
    p = gap.params_from_args(["mass_kg=200", "load_w=7", "gravity_gradient=true", "ic=demo"])
    assert p == LEOParams(mass_kg=200.0, load_w=7.0, gravity_gradient=True, ic="demo")
    p = gap.params_from_args(["panel_normal_b=0,1,0", "n_decisions=10"])
    assert p.panel_normal_b == (0.0, 1.0, 0.0) and p.n_decisions == 10


def test_distribution_statistics() -> None:
    v = list(range(1, 21))  # 1..20: median 10.5; p90 at rank 0.9 * 19 = 17.1 -> 18.1
    d = gap.distribution([float(x) for x in reversed(v)])
    assert d == {"median": 10.5, "p90": pytest.approx(18.1), "max": 20.0}
    assert all(math.isnan(x) for x in gap.distribution([1.0, math.nan, 2.0]).values())
    # NaN is never "met", wherever it sits among the ICs.
    nan_d = dict.fromkeys(gap.QUANTITIES, gap.distribution([math.nan]))
    assert gap.targets_met({"distribution": {"x": {"orbit": nan_d}}}) == {"x": False}


def test_held_out_ics_differ_from_the_calibration_draws() -> None:
    """calibrate.py draws its ICs from seed 0; the default held-out seed gives other ICs."""
    p = LEOParams()
    cal = [p.sample(np.random.default_rng(0)) for _ in range(1)]
    held = gap.held_out_ics(p, 20, gap.HELD_OUT_SEED)
    assert gap.HELD_OUT_SEED != 0 and len(held) == 20
    assert all(ic != cal[0] for ic in held)


def test_calibrate_refuses_a_bad_out_path(tmp_path, capsys) -> None:
    rc = cli.main(["calibrate", "leo", "--out", str(tmp_path / "no" / "cal.json")])
    assert rc == 2 and "its folder does not exist" in capsys.readouterr().err
    rc = cli.main(["calibrate", "leo", "--out", str(tmp_path)])
    assert rc == 2 and "is a folder" in capsys.readouterr().err
