"""Agent specs: one builder, the exact dicts the studies hash into their job ids."""

from __future__ import annotations

from pathlib import Path

import pytest

from opsrl.cli import build_parser
from opsrl.errors import ConfigError
from opsrl.studies import compare as cmp
from opsrl.studies.runner import Job
from opsrl.studies.specs import agent_spec, agent_specs, shield_file_specs


def test_table4_specs_are_the_dicts_compare_always_wrote(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    tl = str(out / "ga" / "timeline.json")
    assert agent_specs(out, "leo") == {
        "heuristic": {"kind": "baseline", "arg": "heuristic", "shield": False},
        "GA timeline": {"kind": "timeline", "arg": tl, "shield": False},
        "shielded GA timeline": {"kind": "timeline", "arg": tl, "shield": True},
        "PPO": {"kind": "ppo", "arg": str(out / "ppo"), "shield": False},
        "shielded PPO": {"kind": "ppo", "arg": str(out / "shielded_ppo"), "shield": True},
        "random": {"kind": "baseline", "arg": "random", "shield": False},
    }
    assert list(agent_specs(out, "leo")) == list(cmp.AGENTS)
    assert cmp.agent_specs is agent_specs  # compare and robustness use this one builder


def test_shield_file_specs_keep_the_job_ids(tmp_path: Path) -> None:
    """The specs of `opsrl study robustness --shield-file` as cli.py built them by hand."""
    f = tmp_path / "robust.json"
    got = shield_file_specs([f], tmp_path / "cmp")
    path = str(f.resolve())
    want = {
        "always-science behind robust.json": {"kind": "baseline", "arg": "always-science",
                                              "shield": False, "shield_file": path},
        "PPO behind robust.json": {"kind": "ppo", "arg": str(tmp_path / "cmp" / "ppo"),
                                   "shield": False, "shield_file": path},
    }  # fmt: skip
    assert got == want
    fn = "opsrl.studies.robustness:evaluate_point"
    assert [Job(fn, {"spec": s}).id for s in got.values()] == [
        Job(fn, {"spec": s}).id for s in want.values()
    ]
    assert list(shield_file_specs([f])) == ["always-science behind robust.json"]
    args = build_parser().parse_args(
        ["study", "robustness", "--task", "leo", "--out", "x", "--shield-file", str(f)]
    )
    assert shield_file_specs(args.shield_file, args.agents_from) == {
        k: v for k, v in want.items() if k.startswith("always")
    }


def test_unknown_kind_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="kind"):
        agent_spec("sb3", "x")


def test_a_multi_seed_compare_gives_its_lowest_seed_to_other_studies(tmp_path: Path) -> None:
    """``opsrl study robustness --agents-from`` a compare over seeds 2-3: seed 2's members."""
    out = tmp_path / "cmp"
    for d in ("ppo/seed_3", "ppo/seed_2", "shielded_ppo/seed_2", "shielded_ppo/seed_3"):
        (out / d).mkdir(parents=True)
        (out / d / "config.yaml").write_text("task: leo\n")
    (out / "ppo" / "config.yaml").write_text("task: leo\n")  # a multi-seed run's own config
    for s in (2, 3):
        (out / "ga" / f"seed_{s}").mkdir(parents=True)
        (out / "ga" / f"seed_{s}" / "timeline.json").write_text("{}")
    specs = agent_specs(out, "leo")
    assert specs["PPO"]["arg"] == str(out / "ppo" / "seed_2")
    assert specs["shielded PPO"]["arg"] == str(out / "shielded_ppo" / "seed_2")
    assert specs["GA timeline"]["arg"] == str(out / "ga" / "seed_2" / "timeline.json")
    extra = shield_file_specs([tmp_path / "s.json"], out)
    assert extra["PPO behind s.json"]["arg"] == str(out / "ppo" / "seed_2")
