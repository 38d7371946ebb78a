"""Agents as plain data: the one builder of the specs that compare, robustness and the CLI use.

A spec is what a worker process needs to rebuild an agent
(:func:`opsrl.studies.compare.make_policy`): ``kind`` (``baseline``, ``timeline`` or
``ppo``), ``arg`` (the baseline's name, the timeline file or the run directory), ``shield``
(behind the task's default shield) and optionally ``shield_file`` (behind that shield file
instead). Specs are part of the robustness study's job ids, so their layout is fixed: the
builders here write exactly the dicts the studies have always hashed.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

KINDS = ("baseline", "timeline", "ppo")


def agent_spec(
    kind: str, arg: str | Path, *, shield: bool = False, shield_file: str | Path | None = None
) -> dict[str, Any]:
    """One agent's spec (module doc); ``arg`` and ``shield_file`` are kept as strings."""
    if kind not in KINDS:
        from opsrl.errors import ConfigError

        raise ConfigError("kind", kind, f"choose one of {list(KINDS)}")
    spec: dict[str, Any] = {"kind": kind, "arg": str(arg), "shield": shield}
    if shield_file is not None:
        spec["shield_file"] = str(shield_file)
    return spec


def agent_specs(out: Path, task: str) -> dict[str, dict[str, Any]]:
    """The six agents of Table 4 of a compare directory ``out``, by name.

    ``task`` is accepted for the callers' symmetry; the specs of every task are the same. In a
    compare over several seeds (members ``seed_<s>/``) each agent is its lowest seed's member.
    """
    timeline = _first_member(Path(out) / "ga", "timeline.json") / "timeline.json"
    return {
        "heuristic": agent_spec("baseline", "heuristic"),
        "GA timeline": agent_spec("timeline", timeline),
        "shielded GA timeline": agent_spec("timeline", timeline, shield=True),
        "PPO": agent_spec("ppo", _first_member(Path(out) / "ppo", "config.yaml")),
        "shielded PPO": agent_spec(
            "ppo", _first_member(Path(out) / "shielded_ppo", "config.yaml"), shield=True
        ),
        "random": agent_spec("baseline", "random"),
    }


def _first_member(base: Path, marker: str) -> Path:
    """The lowest seed's member ``base/seed_<s>/`` when ``base`` holds members, else ``base``."""
    found = sorted(
        (int(p.parent.name[5:]), p.parent)
        for p in base.glob(f"seed_*/{marker}")
        if p.parent.name[5:].isdigit()
    )
    return found[0][1] if found else base  # one seed: the run directory itself


def shield_file_specs(
    shield_files: Sequence[str | Path], agents_from: str | Path | None = None
) -> dict[str, dict[str, Any]]:
    """Agents behind each shield file (``opsrl study robustness --shield-file``).

    Per file: always-science behind it and, with a compare directory ``agents_from``, its
    PPO behind it; named ``"<agent> behind <file name>"``.
    """
    extra: dict[str, dict[str, Any]] = {}
    for f in shield_files:
        name, path = Path(f).name, Path(f).resolve()
        extra[f"always-science behind {name}"] = agent_spec(
            "baseline", "always-science", shield_file=path
        )
        if agents_from:
            extra[f"PPO behind {name}"] = agent_spec(
                "ppo", _first_member(Path(agents_from) / "ppo", "config.yaml"), shield_file=path
            )
    return extra
