"""report.html: self-contained, every figure renders in a real browser, table = results.json."""

from __future__ import annotations

import base64
import importlib.util
import json
import re
import shutil
from pathlib import Path
from typing import Any

import pytest

from opsrl.report import write_report
from opsrl.studies.robustness import signed
from opsrl.tasks.base import ConfigError
from tests.browser import CHROMIUM
from tests.browser import chromium as _chromium
from tests.studies.test_compare import compare_dir  # noqa: F401  (session fixture)


@pytest.fixture(scope="module")
def report(compare_dir: dict[str, Any]) -> Path:  # noqa: F811
    return write_report(compare_dir["out"])


def test_report_is_self_contained(report: Path) -> None:
    page = report.read_text()
    srcs = re.findall(r'src="([^"]*)"', page)
    assert srcs and all(s.startswith("data:image/png;base64,") for s in srcs)
    assert "http://" not in page and "https://" not in page  # opens offline
    results = json.loads((report.parent / "results.json").read_text())
    # Table 4, Fig. 9, training, one trace per agent, and per IC set of the first backend a
    # performance profile and the probabilities of improvement
    expected = 3 + len(results["agents"]) + 2 * 2
    assert len(srcs) == expected
    for name in ("table4.png", "fig9.png", "training.png", "trace-shielded-ppo.png",
                 "profile-random.png", "improvement-demo.png"):  # fmt: skip
        assert (report.parent / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_report_of_a_non_compare_dir_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"results\.json"):
        write_report(tmp_path)
    (tmp_path / "results.json").write_text("{}")
    with pytest.raises(ConfigError, match="not an opsrl compare result"):
        write_report(tmp_path)


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (apt-get install chromium)")
def test_report_renders_in_chromium(report: Path, tmp_path: Path) -> None:
    url = report.resolve().as_uri()
    dom = _chromium("--virtual-time-budget=10000", "--dump-dom", url)
    m = re.search(r'<pre id="render-check" data-all-ok="(\w+)">([^<]*)</pre>', dom)
    assert m is not None, "the page's check script did not run"
    images = json.loads(m.group(2))
    results = json.loads((report.parent / "results.json").read_text())
    assert len(images) == 3 + len(results["agents"]) + 2 * 2
    assert all(im["ok"] and im["w"] > 100 and im["h"] > 100 for im in images), images
    assert m.group(1) == "true"
    # every number of results.json's table is in the rendered table
    table = re.search(r'<table id="table4">(.*?)</table>', dom, re.S)
    assert table is not None
    for name, row in results["agents"].items():
        tr = re.search(rf'<tr data-agent="{re.escape(name)}">(.*?)</tr>', table.group(1), re.S)
        assert tr is not None, name
        for key, ev in row["evaluations"].items():
            assert f'data-key="{key}" data-mean="{ev["mean"]!r}"' in tr.group(1)
            m_ = ev["stats"]["mean"]  # the mean with its 95 % bootstrap interval, and the IQM
            lo, hi = m_["interval"]["lo"], m_["interval"]["hi"]
            assert f"{m_['value']:.4f} [{lo:.4f}, {hi:.4f}]" in tr.group(1)
            assert f'data-lo="{lo!r}" data-hi="{hi!r}"' in tr.group(1)
            assert f"IQM {ev['stats']['iqm']['value']:.4f}" in tr.group(1)
        assert f"{row['interactions']:,}" in tr.group(1)
    shot = tmp_path / "report.png"
    _chromium(f"--screenshot={shot}", "--window-size=1200,3000", url)
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    shutil.copy(shot, report.parent / "screenshot.png")


# -- study sections (Table 3 / Fig. 10, Table 5 / Fig. 12 + Basilisk, Table 6 / Fig. 14) ------


@pytest.fixture(scope="module")
def study_dirs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Tiny real studies: sensitivity, LEO robustness with its Basilisk grid, intrinsic-dim."""
    from opsrl.studies import intrinsic_dim as idim
    from opsrl.studies import robustness as rob
    from opsrl.studies import sensitivity as sens

    root = tmp_path_factory.mktemp("studies")
    sens.sensitivity(
        "stationkeep",
        sens.Preset(timesteps=24 * 32, seeds=2, episodes=5, grid=(("gamma", (0.9, 0.99)),)),
        root / "sens",
        workers=2,
        progress=False,
    )
    specs = {"heuristic": {"kind": "baseline", "arg": "heuristic", "shield": False}}
    grid = "corners" if importlib.util.find_spec("Basilisk") else "none"
    rob.robustness("leo", rob.Preset(points=2, samples=1), root / "rob", specs=specs,
                   basilisk_grid=grid, task_params={"n_decisions": 6}, workers=2,
                   progress=False)  # fmt: skip
    idim.intrinsic_dim("stationkeep", idim.Preset((4,), 24 * 32, seeds=1, episodes=5),
                       root / "idim", obs_models=("ldr",), workers=2, progress=False)  # fmt: skip
    return {"sens": root / "sens", "rob": root / "rob", "idim": root / "idim"}


def _study_report(cmp_dir: dict[str, Any], study_dirs: dict[str, Path], tmp: Path) -> Path:
    from opsrl.cli import main

    home = tmp / "cmp"
    shutil.copytree(cmp_dir["out"], home)
    shutil.copytree(study_dirs["rob"], home / "robustness")  # found inside the compare dir
    argv = ["report", str(home), "--study", str(study_dirs["sens"]),
            "--study", str(study_dirs["idim"])]  # fmt: skip
    assert main(argv) == 0
    return home / "report.html"


def test_report_adds_every_study_table_and_figure(
    compare_dir: dict[str, Any],  # noqa: F811
    study_dirs: dict[str, Path],
    tmp_path: Path,
) -> None:
    page = _study_report(compare_dir, study_dirs, tmp_path).read_text()
    assert [m for m in re.findall(r'<h2 class="study" data-kind="([\w-]+)"', page)] == [
        "robustness", "sensitivity", "intrinsic-dim"]  # fmt: skip
    srcs = re.findall(r'src="([^"]*)"', page)
    # Table 4, Fig. 9, training, a trace per agent, 2 statistics figures per IC set
    base = 3 + len(json.loads((compare_dir["out"] / "results.json").read_text())["agents"]) + 4
    rob = json.loads((study_dirs["rob"] / "results.json").read_text())
    n_rob = 2 if "basilisk" in rob else 1
    assert len(srcs) == base + n_rob + 2  # fig12 (+ fig12_basilisk), fig10, fig14
    assert all(s.startswith("data:image/png;base64,") for s in srcs)
    # the embedded figures are the studies' own PNG files
    b64 = base64.b64encode((study_dirs["sens"] / "fig10.png").read_bytes()).decode()
    assert f"data:image/png;base64,{b64}" in page
    sens = json.loads((study_dirs["sens"] / "results.json").read_text())
    for v in sens["hyperparameters"]["gamma"]["values"]:
        assert f'data-mean="{v["mean"]!r}">{v["mean"]:.4f} &plusmn; {v["std"]:.4f}' in page
    fit = sens["hyperparameters"]["gamma"]["fit"]
    assert f'data-slope="{fit["slope"]!r}"' in page
    h = rob["agents"]["heuristic"]
    assert f'data-nominal="{h["nominal_reward"]!r}">{h["nominal_reward"]:.4f}' in page
    if "basilisk" in rob:
        for p in rob["basilisk"]["points"]:
            c = p["agents"]["heuristic"]
            cell = f"{c['surrogate']:.4f} / {c['basilisk']:.4f} ({signed(c['diff'])})"
            row = re.search(rf'<tr data-point="{p["mass_kg"]:g},{p["load_w"]:g}">(.*?)</tr>',
                            page, re.S)  # fmt: skip
            assert row is not None and cell in row.group(1)
    idim = json.loads((study_dirs["idim"] / "results.json").read_text())
    ldr = idim["obs_models"]["ldr"]
    assert f'data-mean="{ldr["baseline"]["mean"]!r}"' in page
    assert "2,000" in page  # the paper's Table 6 beside ours
    assert "Incomplete" not in page


def test_report_says_which_study_is_incomplete(study_dirs: dict[str, Path], tmp_path: Path) -> None:
    # interrupted before results.json: the job records are there, the report says so
    part = tmp_path / "part"
    shutil.copytree(study_dirs["idim"], part)
    (part / "results.json").unlink()
    (part / "jobs" / "abc.failed.json").write_text(json.dumps({"error": "ValueError: boom"}))
    page = write_report(part).read_text()
    n_done = len([f for f in (part / "jobs").glob("*.json") if ".failed" not in f.name])
    assert f"<b>Incomplete:</b> no results.json yet ({n_done} job(s) finished, 1 failed " in page
    assert "ValueError: boom" in page and f"--out {part}" in page
    # a sensitivity table built from part of its jobs says how many are missing
    sens = tmp_path / "sens"
    shutil.copytree(study_dirs["sens"], sens)
    r = json.loads((sens / "results.json").read_text())
    assert "Incomplete" not in write_report(sens).read_text()  # the baseline is shared: fine
    v0 = r["hyperparameters"]["gamma"]["values"][0]
    v0["n"] -= 1
    r["failed"] = ["0123456789abcdef"]
    (sens / "results.json").write_text(json.dumps(r))
    page = write_report(tmp_path / "part", [sens]).read_text()
    short = f"gamma={v0['value']:g} ({v0['n']} of {r['preset_values']['seeds']} seeds)"
    assert f"1 job(s) of the table failed; values short of seeds: {short}" in page
    # a Basilisk grid the preset asked for but not yet finished
    rob = tmp_path / "rob"
    shutil.copytree(study_dirs["rob"], rob)
    r = json.loads((rob / "results.json").read_text())
    r.pop("basilisk", None)
    r["preset_values"]["basilisk_grid"] = "coarse"
    (rob / "results.json").write_text(json.dumps(r))
    assert "the Basilisk comparison of the coarse grid has not finished" in (
        write_report(rob).read_text()
    )


def test_report_refuses_what_is_no_study(tmp_path: Path) -> None:
    from opsrl.report import study_section

    with pytest.raises(ConfigError, match="not an opsrl study directory"):
        study_section(tmp_path)
    (tmp_path / "results.json").write_text('{"schema": "opsrl-compare/1"}')
    with pytest.raises(ConfigError, match="not an opsrl study result"):
        study_section(tmp_path)


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (apt-get install chromium)")
def test_study_report_renders_in_chromium(
    compare_dir: dict[str, Any],  # noqa: F811
    study_dirs: dict[str, Path],
    tmp_path: Path,
) -> None:
    report = _study_report(compare_dir, study_dirs, tmp_path)
    url = report.resolve().as_uri()
    dom = _chromium("--virtual-time-budget=10000", "--dump-dom", url)
    m = re.search(r'<pre id="render-check" data-all-ok="(\w+)">([^<]*)</pre>', dom)
    assert m is not None and m.group(1) == "true"
    images = {im["id"]: im for im in json.loads(m.group(2))}
    for stem in (
        "robustness-robustness-fig12",
        "sensitivity-sens-fig10",
        "intrinsic-dim-idim-fig14",
    ):
        assert images[stem]["ok"] and images[stem]["w"] > 300, images
    shot = tmp_path / "report.png"
    _chromium(f"--screenshot={shot}", "--window-size=1200,6000", url)
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    shutil.copy(shot, report.parent / "screenshot.png")
