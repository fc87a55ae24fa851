"""The README's and the docs' examples run as written: each code block marked ``<!-- example: runs
-->`` (or ``<!-- example: prints "..." -->``, whose last printed line must be that) runs in an
empty folder: a ``python`` block in a fresh interpreter, a ``bash`` block as one script that stops
at its first failing command, with this interpreter's ``python`` first on the PATH."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
MARKED = re.compile(r'<!-- example: (runs|prints "([^"]*)") -->\n```(python|bash)\n(.*?)```', re.S)


def examples():
    """Each marked block once (a docs page may repeat one of the README's), named by its page."""
    seen, found = set(), []
    for page in PAGES:
        for i, (_, printed, language, code) in enumerate(MARKED.findall(page.read_text())):
            if (language, code) not in seen:
                seen.add((language, code))
                found.append(pytest.param(language, code, printed or None,
                                          id=f"{page.stem}-{i}-{language}"))  # fmt: skip
    assert MARKED.search(PAGES[0].read_text()), "the README marks no example"
    return found


@pytest.mark.parametrize("language, code, printed", examples())
def test_a_readme_example_runs_as_written(tmp_path, language, code, printed):
    command = [sys.executable, "-c", code] if language == "python" else ["bash", "-ec", code]
    path = f"{Path(sys.executable).parent}:{os.environ.get('PATH', '/usr/bin:/bin')}"
    out = subprocess.run(
        command, cwd=tmp_path, capture_output=True, text=True, timeout=600,
        env={**os.environ, "PATH": path},
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    if printed is not None:
        assert out.stdout.strip().splitlines()[-1] == printed
