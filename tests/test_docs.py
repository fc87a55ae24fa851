"""The README a user reads first, and the documentation site: built strict, read in a browser,
its configuration page complete."""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "docs"))

import check_site  # noqa: E402

DOCS_EXTRA = ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers.python")
missing = [m for m in DOCS_EXTRA if importlib.util.find_spec(m.split(".")[0]) is None]
needs_docs = pytest.mark.skipif(
    bool(missing),
    reason=f"the docs extra is not installed ({', '.join(missing)}): pip install -e '.[docs]'",
)
needs_chromium = pytest.mark.skipif(
    check_site.browser() is None,
    reason="no Chromium (Debian's chromium package) for the browser check",
)


def test_the_readme_is_short_and_names_no_date_or_commit():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 300
    assert not re.findall(r"\b20\d\d-\d\d-\d\d\b", text), "a date in the README"
    hashes = [
        w
        for w in re.findall(r"\b[0-9a-f]{7,40}\b", text)
        if re.search(r"[a-f]", w) and re.search(r"\d", w)
    ]
    assert not hashes, f"commit-like words in the README: {hashes}"


def test_the_readmes_links_point_at_files_of_the_repository():
    text = (ROOT / "README.md").read_text()
    links = [x for x in re.findall(r"\]\(([^)#]+)\)", text) if not x.startswith("http")]
    assert links and [x for x in links if not (ROOT / x).exists()] == []


def test_every_docs_page_is_in_the_site_navigation():
    nav = (ROOT / "mkdocs.yml").read_text()
    pages = sorted(p.name for p in (ROOT / "docs").glob("*.md"))
    assert pages and [p for p in pages if p not in nav] == []


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The site as ``mkdocs build --strict`` makes it: a warning (a broken link, a page the
    docstrings cannot render) fails the build."""
    out = tmp_path_factory.mktemp("site") / "site"
    build = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert build.returncode == 0, build.stderr[-3000:]
    return out


@needs_docs
def test_the_site_builds_strict_with_every_page(site):
    built = {p.relative_to(site).as_posix() for p in site.rglob("*.html")}
    for page in (ROOT / "docs").glob("*.md"):
        assert page.with_suffix(".html").name in built
    reports = sorted(p.parent.name for p in (ROOT / "results").glob("*/report.md"))
    assert reports and all(f"results/{r}/report.html" in built for r in reports)
    assert "results/cliffwalk.png" in {p.relative_to(site).as_posix() for p in site.rglob("*.png")}


@needs_docs
def test_the_configuration_page_lists_every_key_of_every_recipe(site):
    from chapter_trl.algos import ALGORITHMS
    from chapter_trl.schema import schema
    from chapter_trl.sections import keys

    page = (site / "configuration.html").read_text()
    for recipe in ALGORITHMS:
        section = page.split(f'<h2 id="{recipe}"', 1)[1].split("<h2 ", 1)[0]
        missing = [k.name for k in keys(schema(recipe)) if f"<code>{k.name}</code>" not in section]
        assert not missing, f"{recipe}: keys missing from the configuration page: {missing}"


@needs_docs
@needs_chromium
def test_every_page_renders_in_chromium_with_its_images_and_links(site):
    assert check_site.main(["--site", str(site)]) == 0


@needs_docs
@needs_chromium
def test_the_browser_check_names_a_broken_image_a_broken_link_and_a_missing_anchor(site, tmp_path):
    copy = tmp_path / "site"
    shutil.copytree(site, copy)
    page = copy / "tasks.html"
    broken = (
        '<img src="no-such.png"><a href="no-such-page.html">x</a>'
        '<a href="recipes.html#no-such-anchor">y</a>'
    )
    page.write_text(page.read_text().replace("</article>", broken + "</article>", 1))
    server = check_site.serve(copy)
    try:
        port = server.server_address[1]
        found = check_site.failures(
            [check_site.read_page(copy, check_site.browser(), port, "/tasks.html")]
        )
    finally:
        server.shutdown()
    assert found == [
        "/tasks.html: image no-such.png did not load",
        "/tasks.html: link no-such-page.html does not resolve",
        "/tasks.html: link recipes.html#no-such-anchor does not resolve",
    ]
