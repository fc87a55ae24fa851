"""The runs per CPU kind in each cell: a run reproduces on its own kind only."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

from chapter_trl.report.io import (
    Design,
)

UNRECORDED = "not recorded"  # runs from before the summary recorded its CPU


def _cpu_field(value) -> str:
    """A recorded CPU field as text: a list of ISA flags joined, anything else as it is."""
    return ", ".join(value) if isinstance(value, list) else str(value)


# the recorded fields that change a run's arithmetic: two CPUs that differ in one are two kinds
ARITHMETIC_FIELDS = ("isa", "torch_capability", "blas")


def _cpu_kinds(cpus: list[dict]) -> Callable[[dict], str]:
    """A function naming the CPU kind of each of ``cpus`` in the report: a kind is a model and
    its ``ARITHMETIC_FIELDS`` ("AMD EPYC" names both a Zen 2 with AVX2 and a Zen 5 with
    AVX-512), named by the model where one kind has it, else by the model and the fields that
    tell its kinds apart. A field some of a model's runs did not record (summaries from before
    it was recorded) is unknown, not different, so it does not split that model."""
    common: dict[str, set] = {}
    for cpu in cpus:
        common.setdefault(cpu["model"], set(ARITHMETIC_FIELDS)).intersection_update(cpu)

    def key(cpu: dict) -> tuple[str, ...]:
        fields = [f for f in ARITHMETIC_FIELDS if f in common[cpu["model"]]]
        return (cpu["model"], *(_cpu_field(cpu[f]) for f in fields))

    keys = dict.fromkeys(map(key, cpus))  # in order of first appearance
    labels = {}
    for k in keys:
        twins = [t for t in keys if t[0] == k[0]]
        differ = [i for i in range(1, len(k)) if len({t[i] for t in twins}) > 1]
        labels[k] = f"{k[0]} ({'; '.join(k[i] for i in differ)})" if differ else k[0]
    return lambda cpu: labels[key(cpu)]


def machines_section(design: Design, runs) -> list[str]:
    """Per cell, how many of its runs ran on each CPU kind, as each run's summary records it
    (``chapter_trl.machine.cpu_info``): the same seed gives another trajectory on another CPU
    kind, so a run reproduces only on its own kind, and a reader sees which cells mix kinds."""
    ordered = sorted(runs.items())
    kind_of = _cpu_kinds([r.summary["cpu"] for _, r in ordered if r.summary.get("cpu")])
    kinds: dict[str, dict[str, list]] = {}  # CPU kind -> field -> the values its runs record
    counts: dict[str, Counter] = {}
    for (cell, _, _), run in ordered:
        cpu = run.summary.get("cpu")
        kind = UNRECORDED
        if cpu:
            kind = kind_of(cpu)
            fields = kinds.setdefault(kind, {})
            for key, value in cpu.items():
                if key != "model" and value not in fields.setdefault(key, []):
                    fields[key].append(value)
        counts.setdefault(cell, Counter())[kind] += 1
    if not counts:
        return []
    columns = [*kinds, *([UNRECORDED] if any(UNRECORDED in c for c in counts.values()) else [])]
    lines = [
        "## Machines",
        "",
        "Runs per CPU kind, from each run's `summary.json` (`cpu`). The same seed gives another "
        "trajectory on another CPU kind (float rounding differs between BLAS paths), so a run "
        "reproduces on its own kind only; the seeds of a cell are independent draws on any.",
        "",
        "| cell | " + " | ".join(columns) + " |",
        "| --- |" + " ---: |" * len(columns),
    ]
    for cell in design.cells:
        if cell in counts:
            lines.append(f"| {cell} | " + " | ".join(str(counts[cell][m]) for m in columns) + " |")
    lines.append("")
    labels = {"isa": "ISA", "torch_capability": "torch dispatch", "blas": "BLAS", "torch": "torch"}
    for kind, fields in kinds.items():
        recorded = [
            f"{label} {' or '.join(map(_cpu_field, fields[key]))}"
            for key, label in labels.items()
            if fields.get(key)
        ]
        lines.append(f"- {kind}: {'; '.join(recorded)}.")
    return [*lines, ""]
