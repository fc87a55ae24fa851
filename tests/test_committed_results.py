"""What is committed under benchmarks/results is only what was run to the end: every committed
run folder of a study holds a summary of a finished run (a stopped or half-written one, swept in
by a broad ``git add``, would be read by the report as a result)."""

import json
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _committed(pattern: str) -> list[str]:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout: nothing committed to check")
    out = subprocess.run(
        ["git", "ls-files", "--", pattern], cwd=ROOT, capture_output=True, text=True, check=True
    )
    return out.stdout.split()


def test_every_committed_run_folder_is_a_finished_run():
    # benchmarks/results/<study>/runs/<run>/...
    folders = {Path(*Path(f).parts[:5]) for f in _committed("benchmarks/results/*/runs/*")}
    assert folders, "no committed run folders found"
    unfinished = []
    for folder in sorted(folders):
        summary = ROOT / folder / "summary.json"
        if not summary.exists():
            unfinished.append(f"{folder}: no summary.json")
        elif json.loads(summary.read_text()).get("stopped_early"):
            unfinished.append(f"{folder}: stopped early")
    assert not unfinished, unfinished
