"""Bounded resources: PRISM and shield files above documented limits are refused up front.

Issue 9 measured a PRISM file of 10^6 commands killed at 24 GB (a full-state array per
command), 10^5 commands at 11.7 GB, and a 236 MB shield JSON taking 110 s and 7.4 GB to be
rejected. Big inputs are generated in tmp_path; the limits are monkeypatched lower where the
real one would make a slow test, and each real limit has one test that stays fast.
"""

from __future__ import annotations

import json
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from opsrl.cli import main
from opsrl.shields import prism, shieldfile
from opsrl.shields.prism import PrismParseError, read_prism_mdp
from opsrl.shields.shieldfile import load_shield
from opsrl.tasks.base import ConfigError


def _chain(n: int, path: Path) -> Path:
    """An n-state PRISM mdp with one command per state (two updates each)."""
    lines = ["mdp", "module m", f"  s : [0..{n - 1}] init 0;"]
    lines += [f"  [a] s={k} -> 0.5:(s'={(k + 1) % n}) + 0.5:(s'={k});" for k in range(n)]
    lines += ["endmodule", 'label "fail" = s=0;']
    path.write_text("\n".join(lines) + "\n")
    return path


def test_prism_memory_is_proportional_to_the_model(tmp_path: Path) -> None:
    """2,000 commands over 2,000 states: a guard mask and a successor array over all states
    per command (the old parser) would hold 2,000 x 2,000 x 17 B = 68 MB; the model itself
    is 4,000 rows."""
    path = _chain(2000, tmp_path / "chain.prism")
    tracemalloc.start()
    try:
        game = read_prism_mdp(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert len(game.src) == 4000 and game.n_states == 2000
    assert peak < 20e6, peak


def test_prism_commands_at_the_real_limit_are_refused_before_parsing(tmp_path: Path) -> None:
    n = prism.MAX_PRISM_COMMANDS + 1
    path = tmp_path / "many.prism"
    body = "  [a] s=1 -> 1:(s'=1);\n" * n
    path.write_text(f"mdp\nmodule m\n  s : [0..9] init 0;\n{body}endmodule\n")
    t0 = time.perf_counter()
    with pytest.raises(PrismParseError) as e:
        read_prism_mdp(path)
    assert time.perf_counter() - t0 < 5.0
    # the first command over the limit is on line 3 + MAX + 1
    assert f"many.prism:{3 + n}: {n} commands exceed the limit of 100000" in str(e.value)


def test_prism_states_at_the_real_limit(tmp_path: Path) -> None:
    ok = tmp_path / "ok.prism"
    ok.write_text("mdp\nmodule m\n  x : [0..999];\n  y : [0..999];\n"
                  "  [a] x=0 & y=0 -> 1:true;\nendmodule\n")  # fmt: skip
    assert read_prism_mdp(ok).n_states == 1_000_000 == prism.MAX_READ_STATES
    big = tmp_path / "big.prism"
    big.write_text(ok.read_text().replace("y : [0..999]", "y : [0..1000]"))
    with pytest.raises(PrismParseError, match=r"big\.prism:4: 1001000 states exceed the limit"):
        read_prism_mdp(big)


def test_prism_limits_monkeypatched(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = _chain(50, tmp_path / "c.prism")
    monkeypatch.setattr(prism, "MAX_PRISM_COMMANDS", 50)
    assert read_prism_mdp(path).n_states == 50
    monkeypatch.setattr(prism, "MAX_PRISM_COMMANDS", 49)
    with pytest.raises(PrismParseError, match=r"c\.prism:53: 50 commands exceed the limit of 49"):
        read_prism_mdp(path)
    monkeypatch.undo()
    # 50 commands x 50 states = 2,500 guard evaluations
    monkeypatch.setattr(prism, "MAX_PRISM_EVALUATIONS", 2499)
    with pytest.raises(PrismParseError, match=r"c\.prism:3: 50 commands x 50 states exceed 2499"):
        read_prism_mdp(path)
    monkeypatch.undo()
    # 100 transitions: the 50th command (line 53) brings them from 98 to 100
    monkeypatch.setattr(prism, "MAX_PRISM_TRANSITIONS", 99)
    with pytest.raises(PrismParseError, match=r"c\.prism:53: more than 99 transitions"):
        read_prism_mdp(path)
    monkeypatch.undo()
    size = path.stat().st_size
    monkeypatch.setattr(prism, "MAX_PRISM_FILE_BYTES", size - 1)
    with pytest.raises(PrismParseError, match=rf"c\.prism:1: {size} bytes exceed"):
        read_prism_mdp(path)


def test_prism_file_size_at_the_real_limit(tmp_path: Path) -> None:
    path = tmp_path / "huge.prism"
    with path.open("wb") as f:  # sparse: nothing is written, nothing need be read
        f.truncate(prism.MAX_PRISM_FILE_BYTES + 1)
    t0 = time.perf_counter()
    with pytest.raises(PrismParseError, match=f"{prism.MAX_PRISM_FILE_BYTES + 1} bytes exceed"):
        read_prism_mdp(path)
    assert time.perf_counter() - t0 < 1.0


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"mdp\nmodule m\n\x00\x01\x02", r"b\.prism:3: binary file \(NUL byte at offset 13\)"),
        (b"mdp\n// caf\xe9\n", r"b\.prism:2: not UTF-8 text \(byte 10\)"),
    ],
)
def test_binary_prism_is_one_clear_message(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], data: bytes, message: str
) -> None:
    path = tmp_path / "b.prism"
    path.write_bytes(data)
    with pytest.raises(PrismParseError, match=message):
        read_prism_mdp(path)
    out = tmp_path / "s.json"
    assert main(["shield", "synth", "--from-prism", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_shield_file_size_limit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "leo.json"
    assert main(["shield", "synth", "--task", "leo", "--out", str(out)]) == 0
    size = out.stat().st_size
    monkeypatch.setattr(shieldfile, "MAX_SHIELD_FILE_BYTES", size)
    load_shield(out)  # at the limit: read
    monkeypatch.setattr(shieldfile, "MAX_SHIELD_FILE_BYTES", size - 1)
    with pytest.raises(ConfigError, match=f"{size} bytes exceed the shield file limit"):
        load_shield(out)


def test_shield_file_at_the_real_limit_is_refused_unread(tmp_path: Path) -> None:
    path = tmp_path / "huge.json"
    with path.open("wb") as f:
        f.truncate(shieldfile.MAX_SHIELD_FILE_BYTES + 1)
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match="bytes exceed the shield file limit of 67108864"):
        load_shield(path)
    assert time.perf_counter() - t0 < 1.0


# ---------------------------------------------------------------------- schema messages
@pytest.fixture(scope="module")
def leo_doc(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("leo") / "leo.json"
    assert main(["shield", "synth", "--task", "leo", "--out", str(out)]) == 0
    return json.loads(out.read_text())


def _error(tmp_path: Path, doc: dict) -> ConfigError:
    path = tmp_path / "bad.json"
    path.write_text(shieldfile.dump_document(doc))
    with pytest.raises(ConfigError) as e:
        load_shield(path)
    return e.value


@pytest.mark.parametrize(
    ("edit", "field", "value", "why"),
    [
        (lambda d: d["game"]["rows"][2].__setitem__(4, 1.5), "game.rows[2][4]", 1.5,
         "1.5 is greater than the maximum of 1.000000001"),
        (lambda d: d["game"]["rows"][3].__setitem__(0, -1), "game.rows[3][0]", -1,
         "-1 is less than the minimum of 0"),
        (lambda d: d["game"]["rows"][1].__setitem__(1, True), "game.rows[1][1]", True,
         "True is not of type 'integer'"),
        (lambda d: d["states"][4].__setitem__("value", "1"), "states[4].value", "1",
         "'1' is not of type 'number'"),
        (lambda d: d["states"][0].pop("q_value"), "states[0]", None,
         "'q_value' is a required property"),
        (lambda d: d["source"].__setitem__("kind", "pomdp"), "source.kind", "pomdp",
         "'pomdp' is not one of ['mdp', 'game', None]"),
        (lambda d: d.__setitem__("variables", [{"name": "x"}]), "variables", None,
         "is not valid under any of the given schemas"),
    ],
)  # fmt: skip
def test_schema_errors_name_the_json_path_and_value(
    tmp_path: Path, leo_doc: dict, edit, field: str, value: object, why: str
) -> None:
    doc = json.loads(json.dumps(leo_doc))
    edit(doc)
    err = _error(tmp_path, doc)
    assert err.field == field, err
    if value is not None:
        assert err.value == value
    assert why in err.why and "(schema opsrl-shield/1)" in err.why
    text = (tmp_path / "bad.json").read_text()
    if field.startswith("game.rows["):
        i = int(field.split("[")[1].rstrip("]"))
        line = text.index(json.dumps(doc["game"]["rows"][i]))
        assert f"bad.json:{text.count(chr(10), 0, line) + 1}:" in err.why


@pytest.mark.parametrize(
    ("edit", "field", "why"),
    [
        (lambda d: d["states"].pop(), "states", "must list 9 states (one per game state)"),
        (lambda d: d["states"][2]["q_value"].pop(), "states[2].q_value", "must list 3 numbers"),
        (lambda d: d["game"]["labels"]["fail"].append(9), "game.labels.fail[1]",
         "must be a state index in [0, 9)"),
        (lambda d: d["nominal_states"].append("nowhere"), "nominal_states[1]",
         "must be a state name"),
        (lambda d: d.__setitem__("reward_mode", "warp"), "reward_mode", "must be a mode of"),
    ],
)  # fmt: skip
def test_semantic_errors_name_the_json_path(
    tmp_path: Path, leo_doc: dict, edit, field: str, why: str
) -> None:
    doc = json.loads(json.dumps(leo_doc))
    edit(doc)
    err = _error(tmp_path, doc)
    assert err.field == field and why in err.why, err
    assert "bad.json:" in err.why


def test_schema_file_is_the_published_format() -> None:
    sch = shieldfile.schema()
    assert sch["title"] == shieldfile.SCHEMA
    assert sch["properties"]["schema"] == {"const": "opsrl-shield/1"}
    assert set(sch["required"]) == {"schema", "lambda", "spec", "modes", "states", "game"}
    assert np.isclose(sch["properties"]["game"]["properties"]["rows"]["items"]["prefixItems"][4]
                      ["maximum"], 1 + 1e-9)  # fmt: skip
