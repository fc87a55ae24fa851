"""Read the built documentation site as a reader would: every page opened in headless Chromium.

    python docs/check_site.py            # builds the site (mkdocs build --strict), then checks it
    python docs/check_site.py --site DIR # checks a site built already

The site is served on 127.0.0.1 (a port of the OS's choosing) and one checking page, written into
a copy of the site, opens a page in an iframe, as a browser renders it, and reports: the page
rendered (its article has text, it is not the 404 page), every image on it loaded (decoded, with
a width), and every internal link resolves (the file is served, and a ``#fragment`` names an
element of the page it points to). ``chromium --headless --dump-dom`` prints the checking page
once its script has written the report into it. Exits 1 naming each failure; prints one JSON
line. Needs Chromium (Debian's ``chromium`` package) and the docs extra (for the build).
"""

from __future__ import annotations

import argparse
import functools
import http.server
import json
import re
import shutil
import subprocess
import sys
import tempfile
import threading
from html import unescape
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BROWSERS = ("chromium", "chromium-browser", "google-chrome")

# runs inside the checking page: opens each page in an iframe, one after another
CHECKER = """<!doctype html><html><body><pre id="report">running</pre><script>
const pages = %(pages)s;
const frame = document.createElement("iframe");
frame.style.width = "1280px"; frame.style.height = "900px";
document.body.appendChild(frame);
const loaded = (src) => new Promise((done) => { frame.onload = done; frame.src = src; });
const docs = {};
async function parsed(url) {
  if (!(url in docs)) {
    const r = await fetch(url);
    docs[url] = r.ok ? new DOMParser().parseFromString(await r.text(), "text/html") : null;
  }
  return docs[url];
}
async function main() {
  const report = [];
  for (const page of pages) {
    await loaded(page);
    const doc = frame.contentDocument;
    const article = doc.querySelector("article");
    const text = article ? article.innerText.trim() : "";
    const images = [...doc.querySelectorAll("article img")].map((img) => ({
      src: img.getAttribute("src"), ok: img.complete && img.naturalWidth > 0 }));
    const links = [];
    for (const a of doc.querySelectorAll("a[href]")) {
      const href = a.getAttribute("href");
      if (/^(https?:|mailto:|javascript:)/.test(href)) continue;
      const url = new URL(href, frame.contentWindow.location.href);
      if (url.origin !== location.origin) continue;
      const target = await parsed(url.pathname);
      let ok = target !== null || !url.pathname.endsWith(".html");
      if (target === null && !url.pathname.endsWith(".html")) {
        ok = (await fetch(url.pathname, {method: "HEAD"})).ok;
      }
      if (ok && url.hash && target) {
        ok = target.getElementById(decodeURIComponent(url.hash.slice(1))) !== null;
      }
      links.push({href, ok});
    }
    report.push({page, title: doc.title, chars: text.length,
                 is404: doc.title.startsWith("404"), images, links});
  }
  document.getElementById("report").textContent = JSON.stringify(report);
}
main().catch((e) => { document.getElementById("report").textContent = "ERROR " + e; });
</script></body></html>
"""


def browser() -> str | None:
    return next((b for b in map(shutil.which, BROWSERS) if b), None)


def build(site: Path) -> None:
    subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet", "-d", str(site)],
        cwd=ROOT, check=True,
    )  # fmt: skip


def pages(site: Path) -> list[str]:
    return sorted(
        "/" + p.relative_to(site).as_posix()
        for p in site.rglob("*.html")
        if p.name != "404.html" and not p.name.startswith("__check__") and "assets" not in p.parts
    )


def serve(site: Path) -> http.server.ThreadingHTTPServer:
    quiet = type("Quiet", (http.server.SimpleHTTPRequestHandler,), {"log_message": lambda *a: None})
    server = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), functools.partial(quiet, directory=str(site))
    )
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


def read_in_browser(site: Path, chromium: str) -> list[dict]:
    """Each page's report, as the checking page wrote it in the browser: one browser a page, so
    that one page's timers and workers never hold up the next."""
    server = serve(site)
    try:
        return [read_page(site, chromium, server.server_address[1], page) for page in pages(site)]
    finally:
        server.shutdown()


def read_page(site: Path, chromium: str, port: int, page: str) -> dict:
    """One page's report ({page, title, chars, is404, images, links}) from a browser of its own,
    the site served on ``port``."""
    checker = site / f"__check__{abs(hash(page))}.html"
    checker.write_text(CHECKER % {"pages": json.dumps([page])})
    with tempfile.TemporaryDirectory() as profile:
        out = subprocess.run(
            [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
             f"--user-data-dir={profile}", "--virtual-time-budget=30000", "--dump-dom",
             f"http://127.0.0.1:{port}/{checker.name}"],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
    checker.unlink()
    match = re.search(r'<pre id="report">(.*?)</pre>', out.stdout, re.S)
    if not match or not match.group(1).startswith("["):
        raise SystemExit(f"{page}: the checking page did not finish: {match and match.group(1)!r}"
                         f"\n{out.stderr[-2000:]}")  # fmt: skip
    return json.loads(unescape(match.group(1)))[0]


def failures(report: list[dict]) -> list[str]:
    found = []
    for page in report:
        name = page["page"]
        if page["is404"] or page["chars"] < 20:
            found.append(f"{name}: did not render ({page['chars']} characters, {page['title']!r})")
        found += [f"{name}: image {i['src']} did not load" for i in page["images"] if not i["ok"]]
        found += [
            f"{name}: link {a['href']} does not resolve" for a in page["links"] if not a["ok"]
        ]
    return found


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--site", type=Path, help="a built site (default: build one)")
    args = ap.parse_args(argv)
    chromium = browser()
    if chromium is None:
        raise SystemExit(
            "no Chromium found (" + ", ".join(BROWSERS) + "): apt-get install chromium"
        )
    with tempfile.TemporaryDirectory() as tmp:
        site = Path(tmp) / "site"
        if args.site:
            shutil.copytree(args.site, site)
        else:
            build(site)
        report = read_in_browser(site, chromium)
    found = failures(report)
    for line in found:
        print(line)
    print(json.dumps({
        "pages": len(report), "images": sum(len(p["images"]) for p in report),
        "links": sum(len(p["links"]) for p in report), "failures": len(found),
    }))  # fmt: skip
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
