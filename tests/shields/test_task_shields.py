"""The tasks' shields end to end: random policies, Storm cross-checks, the ``shield`` CLI.

"Avoidable failure": an episode failure (the backend terminates the episode) whose discrete
safety state at the *start of the failing decision* was in the shield's winning region
(value exactly 1). From there the lambda = 1 shield only allows modes that, per the task's
safety model, cannot reach ``fail``, so such a failure is a failure of the shield (or of
the model), not bad luck. Failures from states outside the winning region (e.g. random ICs
that start beyond an operational limit) are not avoidable by any mode choice of the model.
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

import opsrl  # noqa: F401  (registers the Gymnasium ids)
from opsrl.cli import main as opsrl_main
from opsrl.envs.core import BatchCore
from opsrl.envs.shield_workflow import synthesize_file
from opsrl.envs.shielding import default_shield
from opsrl.shield_cli import add_parser, cmd_synth
from opsrl.shields.prism import read_prism_mdp
from opsrl.shields.shieldfile import build_document, dump_document, load_shield, prism_paths
from opsrl.shields.verify import verify_file
from opsrl.tasks.base import ConfigError

N_EPISODES = 1000
TASKS = ("stationkeep", "leo")


@functools.lru_cache(maxsize=8)
def random_rollouts(
    task: str, shielded: bool, n: int = N_EPISODES, seed: int = 0, policy: str = "random"
) -> dict:
    """One episode per spacecraft of the uniformly random (or always-science) policy,
    nominal parameters."""
    shield = default_shield(task)
    win = shield.value >= 1.0
    core = BatchCore(task, n, shield=shield if shielded else None, autoreset=False)
    core.seed([seed + i for i in range(n)])
    core.reset()
    rng = np.random.default_rng(seed)
    alive = np.ones(n, dtype=bool)
    failed = np.zeros(n, dtype=bool)
    avoidable = np.zeros(n, dtype=bool)
    left_winning = np.zeros(n, dtype=bool)
    interventions = 0
    s = shield.classify(core.backend.summary(core.state))
    for _ in range(core.max_steps):
        if policy == "random":
            out = core.step(rng.integers(core.task.n_modes, size=n))
        else:
            out = core.step(np.zeros(n, dtype=np.int64))  # science, whatever the state
        s_next = shield.classify(out.info)
        new_fail = alive & out.terminated
        failed |= new_fail
        avoidable |= new_fail & win[s]
        left_winning |= alive & win[s] & ~win[s_next] & ~out.terminated
        interventions += int(np.sum(out.info["shield_intervened"] & alive))
        alive &= ~(out.terminated | out.truncated)
        s = s_next
        if not alive.any():
            break
    return {
        "fail_rate": float(failed.mean()),
        "failures": int(failed.sum()),
        "avoidable": int(avoidable.sum()),
        "left_winning": int(left_winning.sum()),
        "preventable": int((failed & (avoidable | left_winning)).sum()),
        "interventions": interventions,
    }


@pytest.mark.parametrize("task", TASKS)
def test_shielded_random_policy_has_no_avoidable_failures(task: str) -> None:
    r = random_rollouts(task, True)
    assert r["avoidable"] == 0, r
    # the shield keeps the discrete state in the winning region (the model is not violated)
    assert r["left_winning"] == 0, r


@pytest.mark.parametrize("task", TASKS)
def test_unshielded_random_policy_fails_more_than_shielded(task: str) -> None:
    """The shield never makes things worse; shielded random runs never fail and never leave
    the winning region.

    Measured (1,000 episodes, nominal parameters, random ICs): stationkeeping 11 unshielded
    failures (4 from the winning region, all 11 preventable) vs. 0 shielded, with 1,056
    interventions; LEO surrogate 0 vs. 0 failures, the shield intervening 29 times.
    """
    unshielded, shielded = random_rollouts(task, False), random_rollouts(task, True)
    assert shielded["failures"] <= unshielded["failures"]
    assert shielded["failures"] == 0 and shielded["left_winning"] == 0, shielded
    assert shielded["interventions"] > 0, shielded  # the shield was at work
    assert unshielded["interventions"] == 0
    if task == "stationkeep":
        assert unshielded["avoidable"] > 0 and unshielded["preventable"] == unshielded["failures"]


@pytest.mark.parametrize(("task", "at_most"), [("stationkeep", 0.03), ("leo", 0.0)])
def test_uniformly_random_modes_rarely_fail(task: str, at_most: float) -> None:
    """Uniformly random modes estimate, charge or desaturate two thirds of the time, so they
    rarely fail at nominal parameters (measured: 1.1 % on stationkeeping, 0 % on the LEO
    surrogate); test_shield_rescues_a_reckless_policy uses always-science instead."""
    r = random_rollouts(task, False)
    assert r["fail_rate"] <= at_most, r
    if task == "stationkeep":
        assert r["failures"] > 0, r


@pytest.mark.parametrize("task,n", [("stationkeep", 1000), ("leo", 200)])
def test_shield_rescues_a_reckless_policy(task: str, n: int) -> None:
    """Random modes rarely fail here (they charge, desaturate and estimate a third of the
    time each), so the policy that ignores safety is always-science: it fails in most
    episodes unshielded, and behind the shield never fails from the winning region."""
    unshielded = random_rollouts(task, False, n, policy="science")
    shielded = random_rollouts(task, True, n, policy="science")
    assert unshielded["fail_rate"] > 0.5, unshielded
    # and the shield would have prevented most of those failures: the episode either failed
    # from the winning region or left it on the way
    assert unshielded["preventable"] > 0.5 * n, unshielded
    assert shielded["avoidable"] == 0, shielded
    # the expert model is not exactly sound for the true dynamics: allow a 1 % leak
    assert shielded["left_winning"] <= 0.01 * n, shielded
    assert shielded["fail_rate"] < 0.05, shielded
    assert shielded["interventions"] > 0


@pytest.mark.basilisk
def test_one_shielded_basilisk_episode() -> None:
    pytest.importorskip("Basilisk")
    import gymnasium

    env = gymnasium.make("opsrl/LEOHealthBasilisk-v0", shield=True)
    try:
        core = env.unwrapped.core  # type: ignore[attr-defined]
        shield = core.shield
        assert shield is not None
        win = shield.value >= 1.0
        env.reset(seed=3)
        rng = np.random.default_rng(0)
        steps = interventions = 0
        term = trunc = False
        while not (term or trunc):
            s = int(shield.classify(core.backend.summary(core.state))[0])
            _, _, term, trunc, info = env.step(int(rng.integers(3)))
            steps += 1
            interventions += int(bool(info["shield_intervened"]))
            assert not (term and win[s]), f"avoidable failure at decision {steps}: {info}"
        assert info["episode_interventions"] == interventions
    finally:
        env.close()
    assert steps == core.max_steps == 540 and trunc and not term


# ---------------------------------------------------------------------- Storm cross-check
@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize(("kind", "lam"), [("mdp", 1.0), ("mdp", 0.5), ("game", 1.0)])
def test_exported_task_models_match_storm(tmp_path: Path, task: str, kind: str, lam: float) -> None:
    pytest.importorskip("stormpy")
    out, base = tmp_path / "shield.json", tmp_path / "game.prism"
    assert main(["synth", "--task", task, "--kind", kind, "--lambda", str(lam),
                 "--out", str(out), "--prism", str(base)]) == 0  # fmt: skip
    smg, mdp = prism_paths(base)
    res = verify_file(out, mdp)  # Storm reads the exported .mdp.prism itself
    assert res.ok and res.file_problem is None
    assert np.max(np.abs(res.storm_fail - res.ours_fail)) <= 1e-9
    qualitative = (res.ours_fail == 0) | (res.ours_fail == 1)
    assert np.array_equal(res.storm_fail[qualitative], res.ours_fail[qualitative])
    win = res.shield.value >= 1.0
    assert win.any()
    if lam == 1.0:  # Storm: under the lambda = 1 shield fail is unreachable from the winning region
        assert np.all(res.storm_fail[win] == 0.0)
    # the PRISM text reads back as the shield-restricted game
    assert read_prism_mdp(mdp) == res.game.restrict(res.shield.allowed)
    import stormpy

    model = stormpy.build_model(stormpy.parse_prism_program(str(smg)))
    assert model.model_type == stormpy.models.ModelType.SMG
    n_pairs = int(res.game.available.sum())
    assert model.nr_states <= res.game.n_states + n_pairs


def test_estimated_probabilities_verify(tmp_path: Path) -> None:
    pytest.importorskip("stormpy")
    res = synthesize_file(task="stationkeep", estimate=True, episodes=16, steps=10, seed=1)
    est = res.document["source"]["estimate"]
    assert est["episodes"] == 16 and est["steps"] == 10
    uniform = synthesize_file(task="stationkeep")
    assert not np.array_equal(res.game.prob, uniform.game.prob)  # frequencies, not uniform
    out = tmp_path / "est.json"
    out.write_text(json.dumps(res.document))
    assert verify_file(out).ok


# ---------------------------------------------------------------------- CLI round trip
def test_cli_synth_verify_round_trip(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("stormpy")
    out, base = tmp_path / "leo.json", tmp_path / "leo.prism"
    args = ["synth", "--task", "leo", "--lambda", "1.0", "--out", str(out), "--prism", str(base)]
    assert main(args) == 0
    smg, mdp = prism_paths(base)
    assert smg.name == "leo.smg.prism" and mdp.name == "leo.mdp.prism"
    doc = json.loads(out.read_text())
    assert doc["schema"] == "opsrl-shield/1" and doc["source"]["task"] == "leo"
    assert "smg" in smg.read_text() and 'label "fail"' in mdp.read_text()
    assert main(["verify", str(out)]) == 0
    assert main(["verify", str(out), "--prism-mdp", str(mdp)]) == 0
    assert "verified" in capsys.readouterr().out
    # the loaded shield is the task's default one
    shield, game = load_shield(out)
    ref = default_shield("leo")
    assert np.array_equal(shield.allowed, ref.allowed)
    assert np.array_equal(shield.strategy, ref.strategy)
    np.testing.assert_array_equal(shield.value, ref.value)
    assert shield.abstraction == ref.abstraction and game.n_states == 9
    rng = np.random.default_rng(0)
    summary = {
        "omega_BN_norm_rad_s": rng.uniform(0, 0.1, 64),
        "wheel_speed_max_rpm": rng.uniform(0, 2000, 64),
        "stored_charge_wh": rng.uniform(-1, 20, 64),
    }
    modes = rng.integers(3, size=64)
    for got, want in zip(shield.filter(summary, modes), ref.filter(summary, modes), strict=True):
        np.testing.assert_array_equal(got, want)
    # nothing is overwritten without --force
    before = out.read_text()
    assert main(["synth", "--task", "stationkeep", "--out", str(out)]) == 2
    assert out.read_text() == before
    assert main(["synth", "--task", "stationkeep", "--out", str(out), "--force"]) == 0
    assert json.loads(out.read_text())["source"]["task"] == "stationkeep"


def test_random_game_round_trips_through_the_file(tmp_path: Path) -> None:
    """Exact round trip of the game rows (merged successors may sum to 1 + 2e-16)."""
    from opsrl.shields import random_safety_game

    game = random_safety_game(np.random.default_rng(0), 300)
    doc, allowed = build_document(game, 0.8, "G !fail", {"task": None}, None)
    path = tmp_path / "g.json"
    path.write_text(dump_document(doc))
    shield, loaded = load_shield(path)
    assert loaded == game and np.array_equal(shield.allowed, allowed)
    if importlib.util.find_spec("stormpy") is not None:
        assert verify_file(path).ok


def test_verify_fails_on_a_tampered_table(tmp_path: Path) -> None:
    pytest.importorskip("stormpy")
    out = tmp_path / "s.json"
    assert main(["synth", "--task", "leo", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    st = next(s for s in doc["states"] if s["allowed"] == ["desaturation"])
    st["allowed"] = ["science", "desaturation"]  # science can let the wheels fail here
    out.write_text(json.dumps(doc, indent=1))
    assert main(["verify", str(out)]) == 1


def _run_synth(argv: list[str]) -> int:
    """``shield synth`` without the exit-code mapping, so ConfigError propagates."""
    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers(dest="cmd"))
    return cmd_synth(parser.parse_args(["shield", "synth", *argv]))


def test_no_partial_outputs(tmp_path: Path) -> None:
    out = tmp_path / "s.json"
    base = tmp_path / "missing_dir" / "g.prism"
    with pytest.raises(ConfigError, match="does not exist"):
        _run_synth(["--task", "leo", "--out", str(out), "--prism", str(base)])
    assert not out.exists()
    smg, mdp = prism_paths(tmp_path / "g")
    mdp.write_text("keep me")
    assert main(["synth", "--task", "leo", "--out", str(out), "--prism", str(tmp_path / "g")]) == 2
    assert not out.exists() and not smg.exists() and mdp.read_text() == "keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.mdp.prism"]  # no temporaries


@pytest.mark.parametrize("task", ["leo", "stationkeep"])
def test_cli_spec_with_next_obligation_round_trip(tmp_path: Path, task: str) -> None:
    # A 'G (p -> X q)' spec is solved on the monitor product; the file stores the product game
    # (Storm verifies it) and a projection that gives the memoryless per-state table, which
    # must equal the Python API's synthesize_spec.
    from opsrl.envs.shielding import safety_model
    from opsrl.shields.synthesis import synthesize_spec

    model = safety_model(task)
    labels = sorted(model.abstraction.labels())
    p, q = (labels[0], labels[-1]) if task == "stationkeep" else ("charge_low", "wheel_alert")
    spec = f"G !fail & G ({p} -> X !{q})"
    out = tmp_path / "spec.json"
    assert main(["synth", "--task", task, "--spec", spec, "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert list(doc["projection"]) == list(model.abstraction.state_names)
    assert len(doc["game"]["states"]) == model.abstraction.n_states * 3  # 2^1 + 1 monitor states
    shield, game = load_shield(out)
    api, _ = synthesize_spec(model, spec)
    np.testing.assert_array_equal(shield.allowed, api.allowed)
    np.testing.assert_array_equal(shield.strategy, api.strategy)
    np.testing.assert_allclose(shield.value, api.value, atol=1e-12)
    assert shield.nominal_states == api.nominal_states
    assert game.n_states == len(doc["game"]["states"])
    if importlib.util.find_spec("stormpy") is not None:
        res = verify_file(out)
        assert res.ok and res.stored_ok and res.table_ok
        assert int(np.sum(~res.agree)) == 0


@pytest.mark.parametrize(
    ("argv", "field"),
    [
        (["--task", "leo", "--lambda", "1.5"], "lambda"),
        (["--task", "leo", "--spec", "G (charge_low -> X nope)"], "spec"),
        (["--task", "leo", "--spec", "G !nope"], "spec"),
        (["--task", "leo", "--spec", "F fail"], "spec"),
        (["--task", "leo", "--from-prism", "x.prism"], "task"),
        (["--task", "leo", "--estimate", "--episodes", "0"], "episodes"),
        ([], "task"),
    ],
)
def test_synth_rejects_bad_options(tmp_path: Path, argv: list[str], field: str) -> None:
    out = tmp_path / "s.json"
    with pytest.raises(ConfigError) as e:
        _run_synth([*argv, "--out", str(out)])
    assert e.value.field == field
    assert main(["synth", *argv, "--out", str(out)]) == 2
    assert not out.exists()
    with pytest.raises(SystemExit):  # argparse choices
        main(["synth", "--task", "mars", "--out", str(out)])


# ---------------------------------------------------------------------- malformed files
@pytest.fixture(scope="module")
def leo_json(tmp_path_factory: pytest.TempPathFactory) -> str:
    out = tmp_path_factory.mktemp("leo") / "leo.json"
    assert main(["synth", "--task", "leo", "--out", str(out)]) == 0
    return out.read_text()


def _line_of(text: str, needle: str) -> int:
    return text[: text.index(needle)].count("\n") + 1


def _load_error(tmp_path: Path, text: str) -> ConfigError:
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_shield(path)
    assert str(path) in str(e.value)
    return e.value


def test_malformed_json_names_file_and_line(tmp_path: Path, leo_json: str) -> None:
    text = leo_json.replace('"lambda": 1.0,', '"lambda": 1.0', 1)  # missing comma
    err = _load_error(tmp_path, text)
    line = _line_of(text, '"spec"')
    assert f"bad.json:{line}:" in str(err) and "invalid JSON" in str(err)
    err = _load_error(tmp_path, "")
    assert "bad.json:1:1: invalid JSON" in str(err)


@pytest.mark.parametrize(
    ("old", "new", "field", "needle"),
    [
        ('"schema": "opsrl-shield/1"', '"schema": "opsrl-shield/9"', "schema", '"schema"'),
        ('"lambda": 1.0', '"lambda": 2', "lambda", '"lambda"'),
        ("[0, 1, 0, 3, 0.25]", "[0, 1, 0, 30, 0.25]", "game.rows[", "[0, 1, 0, 30"),
        ("[0, 1, 0, 3, 0.25]", "[0, 1, 0, 3, 0.35]", "game.rows[", "[0, 1, 0, 0, 0.25]"),
        ("[0, 1, 0, 3, 0.25]", '[0, 1, 0, 3, "x"]', "game.rows[", '[0, 1, 0, 3, "x"]'),
        ("[0, 1, 0, 3, 0.25]", "[0, 1, 3]", "game.rows[", "[0, 1, 3]"),
        ('"allowed": ["desaturation"]', '"allowed": ["warp"]', "allowed", '"allowed": ["warp"]'),
        ('"strategy": "charge"', '"strategy": "warp"', "strategy", '"strategy": "warp"'),
        ('"name": "fail"', '"name": "oops"', "name", '"name": "oops"'),
        ('"modes": [', '"modes": ["x", ', "modes", '"modes"'),
    ],
)
def test_malformed_shield_fields_name_field_and_line(
    tmp_path: Path, leo_json: str, old: str, new: str, field: str, needle: str
) -> None:
    assert old in leo_json, old
    text = leo_json.replace(old, new, 1)
    err = _load_error(tmp_path, text)
    assert field in err.field
    assert f"bad.json:{_line_of(text, needle)}:" in str(err), str(err)


def test_missing_shield_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_shield(tmp_path / "none.json")
    assert main(["verify", str(tmp_path / "none.json")]) == 2


def test_verify_with_a_missing_prism_file(tmp_path: Path) -> None:
    pytest.importorskip("stormpy")
    out = tmp_path / "s.json"
    assert main(["synth", "--task", "leo", "--out", str(out)]) == 0
    with pytest.raises(ConfigError, match="cannot read") as e:
        verify_file(out, tmp_path / "none.mdp.prism")
    assert e.value.field == "prism_mdp"


# ---------------------------------------------------------------------- user PRISM models
USER_MDP = """// a user's battery/wheel model
mdp
module sc
  b : [0..3] init 3;
  w : [0..2] init 0;
  [work] b>0 & w<2 -> 0.7:(b'=b-1) + 0.3:(b'=b-1)&(w'=w+1);
  [charge] b<3 & w<2 -> 0.9:(b'=b+1) + 0.1:(w'=w+1);
  [charge] b=3 & w<2 -> 1:true;
  [dump] b>0 & w>0 & w<2 -> 1:(w'=w-1)&(b'=b-1);
  [dump] b>1 & w=1 -> 0.8:(w'=0)&(b'=b-1) + 0.2:(w'=2);
  [stay] b=0 | w=2 -> 1:true;
endmodule
label "fail" = b=0 | w=2;
label "full" = b=3;
"""


@pytest.mark.parametrize("lam", [1.0, 0.9])
def test_from_prism_import_is_shielded_and_verified(tmp_path: Path, lam: float) -> None:
    pytest.importorskip("stormpy")
    src = tmp_path / "user.prism"
    src.write_text(USER_MDP)
    out = tmp_path / "user.json"
    assert main(["synth", "--from-prism", str(src), "--lambda", str(lam), "--out", str(out),
                 "--prism", str(tmp_path / "user")]) == 0  # fmt: skip
    shield, game = load_shield(out)
    assert shield.abstraction is None and game.n_states == 12
    assert game.action_names == ("work", "charge", "dump", "stay")
    assert not game.is_mdp  # the two dump commands at w=1, b>1: the environment chooses
    res = verify_file(out, tmp_path / "user.mdp.prism")
    assert res.ok
    fail = game.label_mask("fail")
    assert np.all(shield.value[fail] == 0.0) and np.any(shield.value[~fail] > 0)
    # a second spec over the user's labels
    res2 = synthesize_file(from_prism=src, spec="G !fail & G full", lam=lam)
    assert res2.game.label_mask("fail").sum() > fail.sum()


def test_malformed_prism_names_file_and_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.prism"
    bad.write_text(USER_MDP.replace("0.7:(b'=b-1)", "0.6:(b'=b-1)"))
    out = tmp_path / "s.json"
    with pytest.raises(ConfigError, match=r"bad\.prism:6: probabilities"):
        synthesize_file(from_prism=bad)
    bad.write_text(USER_MDP.replace("endmodule", "endmodul"))
    with pytest.raises(ConfigError, match=r"bad\.prism:\d+:"):
        synthesize_file(from_prism=bad)
    bad.write_text(USER_MDP.replace('label "fail"', 'label "failure"'))
    with pytest.raises(ConfigError, match='declares no label "fail"'):
        synthesize_file(from_prism=bad)
    assert main(["synth", "--from-prism", str(bad), "--out", str(out)]) == 2
    assert main(["synth", "--from-prism", str(bad), "--kind", "game", "--out", str(out)]) == 2
    assert not out.exists()


def test_verify_rejects_a_prism_file_of_another_shield(tmp_path: Path) -> None:
    pytest.importorskip("stormpy")
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main(["synth", "--task", "leo", "--out", str(a), "--prism", str(tmp_path / "a")]) == 0
    assert main(["synth", "--task", "leo", "--lambda", "0", "--out", str(b)]) == 0
    res = verify_file(b, tmp_path / "a.mdp.prism")
    assert res.file_problem is not None and not res.ok
    assert main(["verify", str(b), "--prism-mdp", str(tmp_path / "a.mdp.prism")]) == 1


def main(argv: list[str]) -> int:
    """``opsrl shield ARGV`` through the CLI's entry function."""
    return opsrl_main(["shield", *argv])
