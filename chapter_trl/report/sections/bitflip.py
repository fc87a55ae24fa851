"""HER's Figure 1 from experiments/bitflip.py's results: success per n and seed, and what has not
run."""

from __future__ import annotations

import json
from pathlib import Path

from chapter_trl.plotting import bitflip_figure


def bitflip_section(jsonl: Path, fig_dir: Path) -> str:
    """Figure 1 at the sweep's budgets (runs at other budgets, from earlier budget rules, are
    left out), and the design's runs that have not run yet. The design is the one
    ``experiments/bitflip.py`` wrote beside its results (``bitflip.design.json``)."""
    rows = [json.loads(line) for line in Path(jsonl).read_text().splitlines() if line.strip()]
    design = read_bitflip_design(jsonl)
    budgets = dict(sorted((int(n), frames) for n, frames in design["budgets"].items()))
    rows = [r for r in rows if budgets.get(r["n"]) == r["budget_frames"]]
    path = bitflip_figure(rows, fig_dir / "bitflip.png")
    lines = [
        "## HER's Figure 1: BitFlip-n",
        "",
        f"From `{jsonl}` (`python experiments/bitflip.py`); success = the confirmed 100-episode "
        "rate when a run reached 0.9, else its last eval.",
        "",
        "| n | budget | DQN success per seed | DQN+HER success per seed | DQN+HER frames to 0.9 |",
        "| ---: | ---: | --- | --- | --- |",
    ]
    for n in budgets:
        dqn, her = (_per_seed(rows, n, s, "success") for s in design["methods"].values())
        frames = _per_seed(rows, n, "h", "frames_to_0.9")
        lines.append(f"| {n} | {budgets[n]:,} | {dqn} | {her} | {frames} |")
    lines += ["", f"![BitFlip-n]({path.parent.name}/{path.name})"]
    done = {(r["n"], r["strategy"], r["seed"]) for r in rows}
    missing = []
    for n in budgets:
        for name, strategy in design["methods"].items():
            seeds = [s for s in design["seeds"] if (n, strategy, s) not in done]
            if seeds:
                missing.append(f"{name} n={n} seeds {', '.join(map(str, seeds))}")
    if missing:
        lines += [
            "",
            f"Not run yet: {'; '.join(missing)}. `python experiments/bitflip.py` runs them "
            "(and skips the runs above).",
        ]
    return "\n".join(lines)


def read_bitflip_design(jsonl: Path) -> dict:
    """``<results>.design.json``: the sweep's n, seeds, methods and budget per n."""
    path = Path(jsonl).with_suffix(".design.json")
    if not path.exists():
        raise FileNotFoundError(
            f"{path} is missing: the BitFlip sweep's design, which `python experiments/bitflip.py "
            f"--report --out {jsonl}` writes beside its results"
        )
    return json.loads(path.read_text())


def _per_seed(rows: list[dict], n: int, strategy: str, field: str) -> str:
    """One field of the runs of (n, strategy), seed by seed: "0.93 / 0.95 / -"."""
    mine = sorted(
        (r for r in rows if r["n"] == n and r["strategy"] == strategy), key=lambda r: r["seed"]
    )
    if not mine:
        return "not run"
    fmt = "{:.2f}" if field == "success" else "{:,}"
    return " / ".join("-" if r[field] is None else fmt.format(r[field]) for r in mine)
