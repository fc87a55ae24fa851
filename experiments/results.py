"""Resumable benchmark results: one JSON line per finished run, appended as each run ends."""

from __future__ import annotations

import json
import statistics
from pathlib import Path


class Results:
    def __init__(self, path: Path, key: tuple[str, ...]):
        self.path, self.key = Path(path), key
        self.path.parent.mkdir(parents=True, exist_ok=True)
        lines = self.path.read_text().splitlines() if self.path.exists() else []
        self.rows = [json.loads(line) for line in lines if line.strip()]

    def has(self, **fields) -> bool:
        want = tuple(fields[k] for k in self.key)
        return any(tuple(r[k] for k in self.key) == want for r in self.rows)

    def add(self, row: dict) -> None:
        self.rows.append(row)
        with open(self.path, "a") as f:  # a killed sweep keeps every finished run
            f.write(json.dumps(row) + "\n")


# overrides every sweep run gets: a run stopped by SIGTERM/SIGINT continues from its checkpoint
# when the sweep is started again
RESUMABLE = ["resume=auto"]


def exit_if_stopped(summary: dict) -> None:
    """A run stopped by a signal is not a result: end the sweep without recording it."""
    if summary["stopped_early"]:
        raise SystemExit(
            f"stopped at {summary['frames']} frames; not recorded. The same command resumes "
            f"this run from {summary['run_dir']}"
        )


def spread(values: list[float]) -> dict:
    """Median, min and max of a figure over seeds, and how many seeds: what a benchmark's plot
    and table show per point."""
    return {
        "median": statistics.median(values),
        "min": min(values),
        "max": max(values),
        "seeds": len(values),
    }


def save_figure(fig, ax, path: Path, dpi: int = 110) -> Path:
    """Legend, layout, written to ``path``, closed."""
    import matplotlib.pyplot as plt

    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
