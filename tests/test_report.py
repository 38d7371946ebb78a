"""report.html: self-contained, every figure renders in a real browser, table = results.json."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

from opsrl.report import write_report
from opsrl.tasks.base import ConfigError
from tests.studies.test_compare import compare_dir  # noqa: F401  (session fixture)

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def report(compare_dir: dict[str, Any]) -> Path:  # noqa: F811
    return write_report(compare_dir["out"])


def test_report_is_self_contained(report: Path) -> None:
    page = report.read_text()
    srcs = re.findall(r'src="([^"]*)"', page)
    assert srcs and all(s.startswith("data:image/png;base64,") for s in srcs)
    assert "http://" not in page and "https://" not in page  # opens offline
    results = json.loads((report.parent / "results.json").read_text())
    expected = 3 + len(results["agents"])  # Table 4, Fig. 9, training, one trace per agent
    assert len(srcs) == expected
    for name in ("table4.png", "fig9.png", "training.png", "trace-shielded-ppo.png"):
        assert (report.parent / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_report_of_a_non_compare_dir_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"results\.json"):
        write_report(tmp_path)
    (tmp_path / "results.json").write_text("{}")
    with pytest.raises(ConfigError, match="not an opsrl compare result"):
        write_report(tmp_path)


def _chromium(*args: str) -> str:
    assert CHROMIUM is not None
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=90, check=True).stdout


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (apt-get install chromium)")
def test_report_renders_in_chromium(report: Path, tmp_path: Path) -> None:
    url = report.resolve().as_uri()
    dom = _chromium("--virtual-time-budget=10000", "--dump-dom", url)
    m = re.search(r'<pre id="render-check" data-all-ok="(\w+)">([^<]*)</pre>', dom)
    assert m is not None, "the page's check script did not run"
    images = json.loads(m.group(2))
    results = json.loads((report.parent / "results.json").read_text())
    assert len(images) == 3 + len(results["agents"])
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
            assert f"{ev['mean']:.4f} ± {ev['std']:.4f}" in tr.group(1)
        assert f"{row['interactions']:,}" in tr.group(1)
    shot = tmp_path / "report.png"
    _chromium(f"--screenshot={shot}", "--window-size=1200,3000", url)
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    shutil.copy(shot, report.parent / "screenshot.png")
