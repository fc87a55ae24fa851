"""mkdocs hooks: pages made at build time from what they document, so they cannot drift.

- ``configuration.md``: every recipe's config keys, from the schema (``chapter_trl.schema``).
- ``results/``: the committed study reports with their figures, and the paper experiments'
  figures and result files, read from the repository's ``results/`` folder (the reports are
  written there by ``python -m chapter_trl.report``; the docs do not keep copies).
"""

from __future__ import annotations

from pathlib import Path

from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
CONFIGURATION = """# Configuration keys

Every key a recipe reads, with its type, its default in that recipe
(`chapter_trl/conf/<recipe>.yaml` applied) and what is allowed. A task's tuned file
(`chapter_trl/tuned/<recipe>/<task>.yaml`) changes some defaults for that task: `python -m
chapter_trl show <recipe> task=<task>` prints the config a command line runs. This page is
generated from the schema when the site is built.

"""


def configuration_page() -> str:
    from chapter_trl.schema import config_reference

    return CONFIGURATION + config_reference() + "\n"


def result_files() -> list[Path]:
    """The study reports and their figures, and the files beside them at the top of results/."""
    reports = sorted(RESULTS.glob("*/report.md"))
    figures = [f for r in reports for f in sorted((r.parent / "figures").glob("*.png"))]
    loose = sorted(p for p in RESULTS.glob("*") if p.suffix in (".png", ".jsonl", ".json"))
    return reports + figures + loose


def on_files(files, config):
    files.append(File.generated(config, "configuration.md", content=configuration_page()))
    for path in result_files():
        uri = "results/" + path.relative_to(RESULTS).as_posix()
        files.append(File.generated(config, uri, abs_src_path=str(path)))
    return files
