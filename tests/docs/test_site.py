"""The built site (``make docs``) in headless Chromium: navigation, search, images.

The site is ``site/`` as ``make docs`` just built it (built here into a temporary folder when
it is missing), served by ``http.server`` on 127.0.0.1. Screenshots are saved to
``build/docs-screenshots/`` for a person to look at. Search runs in a web worker, which
browsers do not start from ``file://`` pages: served, it works; opened from disk, it does not
(the docs say so, and a test holds them to it).
"""

from __future__ import annotations

import functools
import http.server
import json
import re
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

from tests.browser import CHROMIUM, chromium, evaluate_until
from tests.docs.examples import ROOT

pytestmark = [
    pytest.mark.docs,
    pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (apt-get install it)"),
]
SHOTS = ROOT / "build" / "docs-screenshots"
SEARCH = """(() => {
  const items = [...document.querySelectorAll('.md-search-result__item a')];
  if (!items.length) return null;
  return {meta: document.querySelector('.md-search-result__meta').textContent,
          hrefs: items.map(a => a.getAttribute('href'))};
})()"""


def nav_pages() -> list[tuple[str, str]]:
    """(title, page.md) of every entry of mkdocs.yml's nav."""
    out: list[tuple[str, str]] = []

    def walk(items: list) -> None:
        for item in items:
            for title, v in item.items():
                if isinstance(v, list):
                    walk(v)
                else:
                    out.append((title, v))

    cfg = yaml.load((ROOT / "mkdocs.yml").read_text(), Loader=yaml.BaseLoader)
    walk(cfg["nav"])
    return out


def _html(page: str) -> str:
    return page[: -len(".md")] + ".html"


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    built = ROOT / "site"
    if not (built / "index.html").exists():
        built = tmp_path_factory.mktemp("site")
        cmd = [sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet", "-d", str(built)]
        subprocess.run(cmd, cwd=ROOT, check=True, timeout=600)
    SHOTS.mkdir(parents=True, exist_ok=True)
    return built


@pytest.fixture(scope="module")
def served(site: Path) -> Iterator[str]:
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args: object) -> None:
            pass

    handler = functools.partial(Quiet, directory=str(site))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    thread.join()


def test_navigation_renders(served: str) -> None:
    dom = chromium("--virtual-time-budget=5000", "--window-size=1400,1000", "--dump-dom",
                   f"{served}/index.html")  # fmt: skip
    links = dict(re.findall(r'<a href="([^"]+)" class="md-nav__link[^"]*">\s*<span[^>]*>\s*'
                            r"([^<]+?)\s*</span>", dom))  # fmt: skip
    pages = nav_pages()
    assert len(pages) >= 20
    for title, page in pages:
        href = _html(page)
        assert links.get(href, "").replace("&amp;", "&") == title, (title, href)
    chromium(f"--screenshot={SHOTS / 'index.png'}", "--window-size=1400,1000",
             "--virtual-time-budget=5000", f"{served}/index.html")  # fmt: skip
    chromium(f"--screenshot={SHOTS / 'cli.png'}", "--window-size=1400,1400",
             "--virtual-time-budget=5000", f"{served}/reference/cli.html")  # fmt: skip
    chromium(f"--screenshot={SHOTS / 'api-shields.png'}", "--window-size=1400,1400",
             "--virtual-time-budget=5000", f"{served}/reference/api/shields.html")  # fmt: skip


def test_search_index_holds_every_page_and_search_finds(served: str, site: Path) -> None:
    index = json.loads((site / "search" / "search_index.json").read_text())
    locations = {d["location"].split("#")[0] for d in index["docs"]}
    for _, page in nav_pages():
        assert _html(page) in locations, page
    found = evaluate_until(f"{served}/index.html?q=shield", SEARCH,
                           screenshot=SHOTS / "search.png")  # fmt: skip
    assert found is not None, "no search result within the timeout"
    assert re.fullmatch(r"\d+ matching documents", found["meta"].strip()), found["meta"]
    assert any(h.startswith(f"{served}/tutorials/shields.html") for h in found["hrefs"]), found


def test_search_from_file_urls_does_not_run_as_the_docs_say(site: Path) -> None:
    url = (site / "index.html").resolve().as_uri() + "?q=shield"
    assert evaluate_until(url, SEARCH, timeout_s=10) is None
    text = (ROOT / "docs" / "release-notes.md").read_text()
    assert "does not work from `file://`" in " ".join(text.split())


def test_every_image_loads(served: str, site: Path) -> None:
    pages = sorted(p.relative_to(site).as_posix() for p in site.rglob("*.html")
                   if "<img " in p.read_text())  # fmt: skip
    assert {"index.html", "getting-started.html", "results/studies.html"} <= set(pages)
    for page in pages:
        dom = chromium("--virtual-time-budget=10000", "--dump-dom", f"{served}/{page}")
        m = re.search(r'<pre id="render-check" hidden="" data-all-ok="(\w+)">([^<]*)</pre>', dom)
        assert m is not None, f"{page}: the render check did not run"
        images = json.loads(m.group(2).replace("&quot;", '"'))
        assert images and all(i["ok"] and i["w"] > 100 and i["h"] > 100 for i in images), page
        assert m.group(1) == "true"
    chromium(f"--screenshot={SHOTS / 'getting-started.png'}", "--window-size=1400,3000",
             "--virtual-time-budget=10000", f"{served}/getting-started.html")  # fmt: skip


def test_strict_build_fails_on_a_broken_link(tmp_path: Path) -> None:
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "index.md").write_text("# Home\n\nSee [a page that is not there](missing.md).\n")
    cfg = yaml.safe_load((ROOT / "mkdocs.yml").read_text().split("\nhooks:")[0])
    cfg.update({"docs_dir": str(docs), "site_dir": str(tmp_path / "site"), "nav": None})
    cfg.pop("exclude_docs", None)
    (tmp_path / "mkdocs.yml").write_text(yaml.safe_dump({k: v for k, v in cfg.items() if v}))
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120, check=False)  # fmt: skip
    assert r.returncode != 0 and "missing.md" in r.stderr, r.stderr[-2000:]
