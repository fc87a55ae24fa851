"""The buffer-size section: cells of one task that differ in replay.capacity (the CER paper's
figure)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from chapter_trl.plotting import pyplot
from chapter_trl.report.format import stat_text
from chapter_trl.report.io import (
    Design,
)
from chapter_trl.report.stats import (
    cell_stats,
)
from chapter_trl.strategies import STRATEGIES


def capacity_cells(design: Design) -> dict[str, list[tuple[int, str]]]:
    """{task: [(capacity, cell), ...]} for the tasks whose cells differ in ``replay.capacity``
    (a capacity sweep, as ``study=buffer_size`` runs), capacities ascending."""
    by_task: dict[str, list[tuple[int, str]]] = {}
    for cell, spec in design.cells.items():
        caps = [o.split("=", 1)[1] for o in spec["overrides"] if o.startswith("replay.capacity=")]
        if caps:
            by_task.setdefault(spec["task"], []).append((int(float(caps[-1])), cell))
    return {t: sorted(v) for t, v in by_task.items() if len(v) > 1}


def capacity_sweep(design: Design, runs, scores, fig_dir: Path) -> str:
    """Cells of one task that differ in ``replay.capacity``: steps to convergence and normalised
    score against the capacity, one line a strategy (the CER paper's buffer-size figure)."""
    by_task = capacity_cells(design)
    if not by_task:
        return ""
    plt = pyplot()

    out = ["## Buffer size", ""]
    fig, axes = plt.subplots(2, len(by_task), figsize=(4.5 * len(by_task), 6), squeeze=False)
    for j, (task, caps) in enumerate(by_task.items()):
        strategies = [s for s in STRATEGIES if all(design.applies(c, s) for _, c in caps)]
        out.append(f"### {task}")
        out.append("")
        out.append("| strategy | " + " | ".join(f"capacity {c:,}" for c, _ in caps) + " |")
        out.append("| --- |" + " --- |" * len(caps))
        steps = cell_stats(design, runs, "steps")
        for i, strategy in enumerate(strategies):
            cells_text = []
            xs, med, lo, hi, auc = [], [], [], [], []
            for cap, cell in caps:
                stat = steps[strategy].get(cell)
                mine = [scores[k] for k in scores if k[0] == cell and k[1] == strategy]
                text = stat_text(stat)
                if mine:
                    text += f"; score {np.mean(mine):.2f}"
                cells_text.append(text)
                if stat is not None:
                    xs.append(cap)
                    med.append(stat.median)
                    lo.append(stat.median - stat.lo)
                    hi.append(stat.hi - stat.median)
                    auc.append(np.mean(mine) if mine else np.nan)
            out.append(f"| `{strategy}` | " + " | ".join(cells_text) + " |")
            if xs:
                axes[0, j].errorbar(
                    xs, med, yerr=[lo, hi], marker="o", capsize=3, color=f"C{i}", label=strategy
                )
                axes[1, j].plot(xs, auc, marker="o", color=f"C{i}", label=strategy)
        out.append("")
        for ax in axes[:, j]:
            ax.set_xscale("log")
            ax.set_xlabel("replay capacity")
            if ax.lines:
                ax.legend(fontsize=7)
            else:  # no finished run yet: say so instead of an empty frame
                ax.text(0.5, 0.5, "no runs yet", ha="center", va="center", transform=ax.transAxes)
        axes[0, j].set_ylabel("steps to convergence (median, 95% CI)")
        axes[1, j].set_ylabel("normalised score (mean over seeds)")
        axes[0, j].set_title(task, fontsize=10)
    fig.tight_layout()
    path = fig_dir / "buffer_size.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    out.append(
        "Cells: steps to convergence as in Table 1; score = normalised score, mean over seeds."
    )
    out.append("")
    out.append(f"![buffer size]({path.parent.name}/{path.name})")
    return "\n".join(out)
