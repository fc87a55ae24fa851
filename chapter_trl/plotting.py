"""matplotlib for files: the Agg backend (no display on these machines, nor in a study's
workers), imported only when a figure is drawn; and the figures that a benchmark and the report
both draw."""

from __future__ import annotations

from pathlib import Path


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def bitflip_figure(rows: list[dict], path: Path) -> Path:
    """The HER paper's Figure 1 from ``experiments/bitflip.py``'s results (one JSON object a
    run): success rate against n, DQN and DQN+HER, a dot per seed and a line through the means."""
    import numpy as np

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for i, (strategy, label) in enumerate((("baseline", "DQN"), ("h", "DQN+HER"))):
        mine = [r for r in rows if r["strategy"] == strategy]
        ns = sorted({r["n"] for r in mine})
        if not ns:
            continue
        ax.scatter(
            [r["n"] for r in mine], [r["success"] for r in mine], color=f"C{i}", s=14, alpha=0.7
        )
        means = [np.mean([r["success"] for r in mine if r["n"] == n]) for n in ns]
        ax.plot(ns, means, color=f"C{i}", marker="o", label=f"{label} (mean; dots: seeds)")
    ax.axhline(0.9, color="k", ls="--", lw=0.7, label="0.9")
    ax.set_xlabel("number of bits n")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title("BitFlip-n (HER paper, Figure 1)", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
