"""What is committed under results/ is only what was run to the end: every committed
run folder of a study holds a summary of a finished run (a stopped or half-written one, swept in
by a broad ``git add``, would be read by the report as a result)."""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from chapter_trl.identity import is_finished

ROOT = Path(__file__).resolve().parents[1]


def _in_git() -> bool:
    return shutil.which("git") is not None and (ROOT / ".git").exists()


def _ls_files(pattern: str) -> list[str]:
    """The tracked files matching ``pattern``; none outside a git checkout (so it can feed a
    parametrisation at import time)."""
    if not _in_git():
        return []
    out = subprocess.run(
        ["git", "ls-files", "--", pattern], cwd=ROOT, capture_output=True, text=True, check=True
    )
    return out.stdout.split()


def _committed(pattern: str) -> list[str]:
    if not _in_git():
        pytest.skip("not a git checkout: nothing committed to check")
    return _ls_files(pattern)


def test_every_committed_run_folder_is_a_finished_run():
    # results/<study>/runs/<run>/...
    folders = {Path(*Path(f).parts[:4]) for f in _committed("results/*/runs/*")}
    assert folders, "no committed run folders found"
    unfinished = []
    for folder in sorted(folders):
        if not is_finished(ROOT / folder):
            unfinished.append(f"{folder}: no summary.json, or stopped early")
    assert not unfinished, unfinished


def _made_by(report: Path) -> list[str]:
    """The arguments of ``python -m chapter_trl.report`` that the report says made it."""
    match = re.search(r"Made by `python -m chapter_trl\.report ([^`]+)`", report.read_text())
    assert match, f"{report}: no 'Made by' command"
    return match.group(1).split()


REPORTS = sorted(str(Path(*Path(f).parts[:2])) for f in _ls_files("results/*/report.md"))


@pytest.mark.slow
@pytest.mark.parametrize("study", REPORTS)
def test_every_committed_report_regenerates_byte_identical(study, tmp_path, monkeypatch):
    """Each committed report is what the report code makes today from the committed run
    folders, by the command its first lines name: a change to the statistics or the wording
    that did not regenerate the reports fails here. Made in a copy (the studies it reads, their
    figures and reports left out), so the checkout is not written; figures are compared by
    name (their pixels depend on matplotlib's version)."""
    from chapter_trl.report import main

    committed = ROOT / study / "report.md"
    args = _made_by(committed)
    folders = [a for i, a in enumerate(args) if i == 0 or args[i - 1] == "--with"]
    for folder in folders:
        shutil.copytree(
            ROOT / folder,
            tmp_path / folder,
            ignore=shutil.ignore_patterns("figures", "report.md", "wandb", "*.lock", "hydra"),
        )
    for i, arg in enumerate(args):
        if i and args[i - 1] == "--bitflip":
            for path in (Path(arg), Path(arg).with_suffix(".design.json")):
                (tmp_path / path).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy(ROOT / path, tmp_path / path)
    monkeypatch.chdir(tmp_path)
    main(args)
    made = tmp_path / study / "report.md"
    assert made.read_text() == committed.read_text(), f"{study}/report.md differs: regenerate it"
    figures = lambda root: sorted(p.name for p in (root / "figures").glob("*.png"))  # noqa: E731
    assert figures(tmp_path / study) == figures(ROOT / study)


@pytest.mark.parametrize("study", REPORTS)
def test_every_named_effect_in_a_committed_report_passes_the_naming_rule(study):
    """Read back from the report as a reader sees it: a pair is named "helps" or "hurts" exactly
    where its score's corrected q is below 0.05 and the score's and the final score's P(with >
    without) lie on that side of 0.5; every named pair is in the closing sentences."""
    text = (ROOT / study / "report.md").read_text()
    rows = [line.split("|")[1:-1] for line in text.splitlines() if line.count("|") == 13]
    rows = [[c.strip() for c in r] for r in rows if r[0].strip() in ("C", "P", "H")]
    if not rows:  # a study's first part: no pair has the seeds yet, so nothing can be named
        assert "over the family of 0 of these 0 comparisons" in text, f"{study}: no rows found"
        assert "Where the technique helps:" not in text and "Where the technique hurts:" not in text
        return
    for letter, cell, pair, _, score, score_p, final, *_, verdict in rows:
        q = re.search(r"\((.+)\)", score_p).group(1)
        point, final_point = float(score.split()[0]), float(final.split()[0])
        expected = ""
        if q != "-" and float(q) < 0.05:
            expected = (
                {True: "helps", False: "hurts"}.get(point > 0.5)
                if ((point > 0.5) == (final_point > 0.5) and 0.5 not in (point, final_point))
                else ""
            )
        assert verdict == expected, (cell, pair, score, score_p, final, verdict)
        if verdict:
            assert (
                f"{letter} on {cell} ({pair})" in text.split(f"Where the technique {verdict}:")[1]
            )
