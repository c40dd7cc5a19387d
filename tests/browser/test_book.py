"""The built book in a real browser: pages load, math is typeset, figures show, nothing is fetched.

Run after ``make book`` (``make test`` does both). Needs Debian's ``chromium``;
without it the test is skipped with the install command, except under CI
(``CI`` set), where a missing browser or book is a failure.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
HTML = ROOT / "book" / "_build" / "html"
CHECKER = Path(__file__).with_name("checker.html")
ARTIFACTS = ROOT / "artifacts" / "screenshots"
IN_CI = bool(os.environ.get("CI"))
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
    "--disable-sync",
    "--disable-quic",
    "--allow-file-access-from-files",
]
SKIP_PAGES = {"genindex.html", "search.html"}


def _browser() -> str:
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path:
        return path
    message = "no Chromium found: install it with `apt-get install -y chromium` to run the book test"
    if IN_CI:
        pytest.fail(message)
    pytest.skip(message)


def _pages() -> list[Path]:
    if not (HTML / "index.html").exists():
        message = f"the book is not built ({HTML}); run `make book` first"
        if IN_CI:
            pytest.fail(message)
        pytest.skip(message)
    return sorted(p for p in HTML.rglob("*.html") if p.name not in SKIP_PAGES and "_static" not in p.parts)


def _chapter_pages() -> list[Path]:
    """Pages listed in the table of contents (the intro and every chapter)."""
    toc = (ROOT / "book" / "_toc.yml").read_text()
    names = re.findall(r"(?:root|file):\s*(\S+)", toc)
    return [HTML / f"{name}.html" for name in names]


def _run(browser: str, *args: str, timeout: int = 120) -> str:
    with tempfile.TemporaryDirectory() as profile:
        proc = subprocess.run(
            [browser, *FLAGS, f"--user-data-dir={profile}", *args],
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    return proc.stdout


def _inspect(browser: str, page: Path) -> dict:
    url = f"{CHECKER.as_uri()}#{page.as_uri()}"
    dom = _run(browser, "--virtual-time-budget=15000", "--dump-dom", url)
    match = re.search(r'<pre id="result">(.*?)</pre>', dom, re.S)
    assert match, f"the checker page did not report on {page.name}"
    text = match.group(1).replace("&quot;", '"').replace("&lt;", "<").replace("&gt;", ">").replace("&amp;", "&")
    return json.loads(text)


def test_no_page_references_the_network():
    """No script, stylesheet, image or frame in the built HTML points at http(s)."""
    pattern = re.compile(r"<(script|link|img|iframe)\b[^>]*\b(src|href)=\"(https?:)?//", re.I)
    offenders = [p.name for p in _pages() if pattern.search(p.read_text(errors="replace"))]
    assert not offenders, f"pages referencing the network: {offenders}"


def test_every_chapter_loads_with_math_and_figures():
    """Each chapter page loads offline, typesets its math, shows every image and fetches only local files."""
    browser = _browser()
    pages = _chapter_pages()
    assert all(p.exists() for p in pages), f"missing pages: {[p.name for p in pages if not p.exists()]}"
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    for page in pages:
        info = _inspect(browser, page)
        assert "exception" not in info, f"{page.name}: {info.get('exception')}"
        assert info["title"], f"{page.name} has no title"
        source = page.read_text(errors="replace")
        if "math notranslate" in source or "\\(" in source:
            assert info["math"] > 0, f"{page.name}: math present but nothing typeset (MathJax did not run)"
        broken = [i["src"] for i in info["images"] if not i["ok"]]
        assert not broken, f"{page.name}: images that did not load: {broken}"
        assert info["resources"], f"{page.name}: the checker saw no resources at all"
        remote = [r for r in info["resources"] if not r.startswith(("file:", "data:", "blob:"))]
        assert not remote, f"{page.name} fetched from the network: {remote}"
        assert info["errors"] == 0, f"{page.name} shows {info['errors']} error outputs"
        shot = f"--screenshot={ARTIFACTS / (page.stem + '.png')}"
        _run(browser, "--virtual-time-budget=8000", "--window-size=1280,2400", shot, page.as_uri())
