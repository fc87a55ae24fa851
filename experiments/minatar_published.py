"""The MinAtar paper's published DQN curves, read off the figure its repository shows, beside ours.

The paper (Young & Tian 2019) and its repository publish learning curves, not a table. The
repository's README shows them as ``img/learning_curves.gif`` (commit 87c2bc8, "consistent with
most recent paper"): per game, DQN, DQN without replay, AC(0.8) and AC(0), "moving average of
returns over 100 episodes" against frames 0-5M, each "the average of 30 independent runs". This
reads the two DQN lines off that image column by column: each plot's frame and tick marks are
found in the image, its tick values are the ones the figure prints (``Y_TICKS``), and a line's
value in a column is the middle of the pixels of its colour there. It averages them over a frame
window (by default 900k-1M, the window ``study=minatar``'s report calls the last 10% of frames)
and prints them beside our runs' training return over the same window (the mean return of the
training episodes that ended in it). The figure belongs to the GPL-3 repository and is not
shipped: clone it and point ``--figure`` at it.

    git clone https://github.com/kenjyoung/MinAtar ../MinAtar
    python experiments/minatar_published.py --figure ../MinAtar/img/learning_curves.gif \\
        --ours results/minatar

Which step size each curve is at: not examples/dqn.py's 2.5e-4 for every game. The paper swept
the step size over powers of 2 and the repository's other figure, ``img/sensitivity_curves.gif``,
plots each line's final return (last 100 episodes at 5M frames) against log2 of it. With
``--sensitivity`` this reads the DQN line there at each power of 2, names each game's best, and
prints where each learning curve ends beside it: a curve ends where its step size's sweep point
is, and on Seaquest, Breakout and Asterix that is the sweep's best (2^-13, 2^-9, 2^-13), not
2^-12 (2.5e-4 is 2^-11.97). With ``--stepsize`` (study=minatar_stepsize's folder) it adds our
baseline runs at each game's best step size beside the published window mean.

    python experiments/minatar_published.py --figure ../MinAtar/img/learning_curves.gif \\
        --sensitivity ../MinAtar/img/sensitivity_curves.gif --stepsize results/minatar_stepsize

What reading a figure gives: the published mean, to within about a line's width (the DQN lines
are ~12 pixels thick, half a return unit on Breakout's axis, two on Space Invaders'). The figure
shades a band around each mean that is narrower than the line for DQN, so it bounds the
published spread without giving it. Seaquest's published curves predate MinAtar 1.0.11's
oxygen-bar fix (the repository's README says so): they are not the game we run.

The last line of output is one JSON object: per game and line, the published window mean and
our runs' values.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from functools import cache, cached_property
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# the figure's plots in reading order (two above, three below) and the tick values each prints
GAMES = ("Seaquest", "Breakout", "Asterix", "Freeway", "SpaceInvaders")
Y_TICKS = {
    "Seaquest": (0, 5, 10, 15, 20),
    "Breakout": (0, 5, 10, 15),
    "Asterix": (0, 5, 10, 15, 20),
    "Freeway": (0, 10, 20, 30, 40, 50),
    "SpaceInvaders": (0, 50, 100, 150, 200),
}
X_MAX = 5_000_000  # the x axis runs 0-5M frames, frame edge to frame edge
# the sensitivity figure (img/sensitivity_curves.gif): final return against log2 of the step size,
# the tick values each plot prints on each axis
SENSITIVITY_Y_TICKS = {
    "Seaquest": (0, 5, 10, 15, 20),
    "Breakout": (5, 10, 15),
    "Asterix": (0, 5, 10, 15, 20),
    "Freeway": (0, 10, 20, 30, 40, 50),
    "SpaceInvaders": (0, 50, 100, 150),
}
SENSITIVITY_X_TICKS = {
    "Seaquest": (-13, -12, -11, -10, -9),
    "Breakout": (-12, -10, -8),
    "Asterix": (-13, -12, -11, -10, -9, -8),
    "Freeway": (-12, -10, -8),
    "SpaceInvaders": (-13, -12, -11, -10, -9),
}
# each line's colour (seaborn's colour-blind palette, as the figure draws them) and our cell
LINES = {"DQN": ((1, 115, 178), ""), "DQN without replay": ((222, 143, 5), "-noreplay")}
DARK = 200  # a pixel whose R + G + B is below this is part of a frame, a tick or text
TOLERANCE = 60  # a pixel within this sum of channel differences is of the line's colour


@dataclass
class Plot:
    """One plot's frame in pixels and its y tick marks as (row, value)."""

    left: int
    right: int
    top: int
    bottom: int
    y_ticks: list[tuple[float, float]]
    x_ticks: list[tuple[float, float]] | None = None  # (column, value), where the x axis is read

    @cached_property
    def _fit(self) -> tuple[float, float]:
        """Slope and offset of the ticks' straight-line fit, rows to values."""
        rows, values = np.array(self.y_ticks).T
        return tuple(np.polyfit(rows, values, 1))

    def value(self, row: float) -> float:
        """The y value at pixel ``row`` (the ticks' straight-line fit)."""
        slope, offset = self._fit
        return float(slope * row + offset)

    def column(self, frames: float) -> int:
        return int(round(self.left + (self.right - self.left) * frames / X_MAX))

    def x_column(self, value: float) -> int:
        """The column of x ``value`` (the x ticks' straight-line fit)."""
        columns, values = np.array(self.x_ticks).T
        slope, offset = np.polyfit(values, columns, 1)
        return int(round(slope * value + offset))


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Start and end (inclusive) of each run of True in a 1-D mask."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2])]


def find_plots(rgb: np.ndarray, y_ticks=Y_TICKS, x_ticks=None, min_height: int = 200) -> list[Plot]:
    """The plots' frames (pairs of long vertical dark lines, in reading order) and their y tick
    marks (dark pixels just left of each frame), labelled in order with ``y_ticks[game]``; with
    ``x_ticks``, the x tick marks too (dark pixels just below each frame)."""
    dark = rgb.sum(axis=2) < DARK
    lines = []  # (top, bottom, first column) of each vertical line, its columns grouped
    for x in range(dark.shape[1]):
        for top, bottom in _runs(dark[:, x]):
            if bottom - top >= min_height:
                # one more column of the same line: adjacent, its ends within a pixel or two
                # (anti-aliasing)
                if lines and lines[-1][2] + lines[-1][3] == x and abs(lines[-1][0] - top) <= 2:
                    lines[-1][3] += 1
                else:
                    lines.append([top, bottom, x, 1])
    lines.sort(key=lambda line: (line[0] // 20, line[2]))  # by row of plots, then left to right
    if len(lines) != 2 * len(GAMES):
        raise ValueError(f"found {len(lines)} long vertical lines, expected {2 * len(GAMES)}")
    plots = []
    for game, (left, right) in zip(GAMES, zip(lines[::2], lines[1::2])):
        top, bottom = left[0], left[1]
        tick_column = dark[top - 5 : bottom + 6, left[2] - 4]  # just outside the left spine
        rows = [top - 5 + (a + b) / 2 for a, b in _runs(tick_column)]
        values = y_ticks[game]
        if len(rows) != len(values):
            raise ValueError(f"{game}: {len(rows)} y tick marks, the figure labels {len(values)}")
        # rows grow downwards, values upwards
        ticks = list(zip(sorted(rows, reverse=True), values))
        plot = Plot(left[2] + left[3] // 2, right[2] + right[3] // 2, top, bottom, ticks)
        if x_ticks is not None:
            tick_row = dark[bottom + 4, plot.left + 3 : plot.right - 2]  # just below the frame
            columns = [plot.left + 3 + (a + b) / 2 for a, b in _runs(tick_row)]
            if len(columns) != len(x_ticks[game]):
                raise ValueError(
                    f"{game}: {len(columns)} x tick marks, the figure labels {len(x_ticks[game])}"
                )
            plot.x_ticks = list(zip(columns, x_ticks[game]))
        plots.append(plot)
    return plots


def read_line(rgb: np.ndarray, plot: Plot, colour, frames: float) -> float:
    """The line's value at ``frames``: the middle row of its colour's pixels in that column
    (NaN where another line covers it there)."""
    return read_column(rgb, plot, colour, plot.column(frames))


def read_column(rgb: np.ndarray, plot: Plot, colour, x: int) -> float:
    """The line's value in pixel column ``x`` (NaN where it is absent or covered there)."""
    column = rgb[plot.top : plot.bottom + 1, x]
    rows = np.flatnonzero(np.abs(column - np.array(colour)).sum(axis=1) < TOLERANCE)
    return plot.value(plot.top + float(np.median(rows))) if len(rows) else float("nan")


@cache
def _rgb(figure: Path) -> np.ndarray:
    """The figure's pixels, read once: ``trajectory`` reads one figure window by window."""
    from PIL import Image

    return np.asarray(Image.open(figure).convert("RGB")).astype(int)


@cache
def _learning_curve_plots(figure: Path) -> list[Plot]:
    """The learning-curve figure's five plots, found once: ``trajectory`` reads it window by
    window."""
    return find_plots(_rgb(figure))


def published(figure: Path, lo: float, hi: float) -> dict[str, dict[str, float]]:
    """{game: {line: its mean over the columns in [lo, hi] frames}}."""
    rgb = _rgb(figure)
    out = {}
    for game, plot in zip(GAMES, _learning_curve_plots(figure)):
        out[game] = {}
        columns = range(plot.column(lo), plot.column(hi) + 1)
        frames = [(c - plot.left) / (plot.right - plot.left) * X_MAX for c in columns]
        for line, (colour, _) in LINES.items():
            values = [read_line(rgb, plot, colour, f) for f in frames]
            read = [v for v in values if not np.isnan(v)]
            out[game][line] = float(np.mean(read)) if read else float("nan")
    return out


def sensitivity(figure: Path) -> dict[str, dict[int, float]]:
    """{game: {log2 step size: the DQN line's final return there}} for each power of 2 inside the
    plot, read off the sensitivity figure (the sweep's points are its line's corners)."""
    rgb = _rgb(figure)
    colour = LINES["DQN"][0]
    out = {}
    plots = find_plots(rgb, SENSITIVITY_Y_TICKS, SENSITIVITY_X_TICKS)
    for game, plot in zip(GAMES, plots):
        out[game] = {}
        for k in range(-20, 0):
            x = plot.x_column(k)
            if plot.left + 3 <= x <= plot.right - 3:
                value = read_column(rgb, plot, colour, x)
                if not np.isnan(value):
                    out[game][k] = value
    return out


@cache
def _baseline_runs(study_dir: Path) -> dict[str, list]:
    """{cell: its finished `baseline` runs, by seed}, loaded once: ``main`` asks ``ours`` and
    ``trajectory`` for the same study's runs."""
    from chapter_trl.report.io import load_design, load_runs

    runs, _ = load_runs(study_dir, load_design(study_dir))
    out: dict[str, list] = {}
    for (cell, strategy, _), run in sorted(runs.items()):
        if strategy == "baseline":
            out.setdefault(cell, []).append(run)
    return out


def ours(study_dir: Path, lo: float, hi: float, suffix=None) -> dict[str, dict[str, list[float]]]:
    """{game: {line: our runs' training return over (lo, hi], by seed}}: `baseline` for DQN,
    the game's ``-noreplay`` cell for DQN without replay. With ``suffix`` ({game: cell suffix}),
    DQN only, from the cells ``<game><suffix>`` (a step size's cells in study=minatar_stepsize)."""
    runs = _baseline_runs(study_dir)
    cells = {
        game: {line: game + end for line, (_, end) in LINES.items()}
        if suffix is None
        else {"DQN": game + suffix[game]}
        for game in GAMES
        if suffix is None or game in suffix
    }
    return {
        game: {
            line: [run.training_return(after=lo, until=hi) for run in runs.get(cell, [])]
            for line, cell in lines.items()
        }
        for game, lines in cells.items()
    }


def trajectory(
    figure: Path, study_dir: Path, stepsize_dir: Path, best: dict[str, int], step=100_000
):
    """{game: [(window end, published, ours at 2.5e-4, ours at the curve's step size)]} by windows
    of ``step`` frames to 1M, for the games with runs at their curve's step size (seed means)."""
    at_default, at_best = _baseline_runs(study_dir), _baseline_runs(stepsize_dir)
    games = [g for g in GAMES if at_best.get(g + stepsize_suffix(best[g]))]
    out = {g: [] for g in games}
    for lo in range(0, 1_000_000, step):
        theirs = published(figure, lo + 1, lo + step)
        for game in games:
            mean = [
                float(np.mean([r.training_return(after=lo, until=lo + step) for r in runs]))
                for runs in (at_default.get(game, []), at_best[game + stepsize_suffix(best[game])])
            ]
            out[game].append((lo + step, theirs[game]["DQN"], *mean))
    return out


def stepsize_suffix(k: int) -> str:
    """The cell suffix study=minatar_stepsize gives a game's runs at step size 2^k."""
    return f"-lr2pow{k}"


def _by_seed(values) -> str:
    return ", ".join(f"{v:.2f}" for v in values) or "-"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--figure", type=Path, required=True, help="MinAtar's img/learning_curves.gif"
    )
    parser.add_argument(
        "--ours", type=Path, default=ROOT / "results" / "minatar", help="a study folder"
    )
    parser.add_argument(
        "--sensitivity",
        type=Path,
        help="MinAtar's img/sensitivity_curves.gif: each curve's step size",
    )
    parser.add_argument(
        "--stepsize",
        type=Path,
        help="study=minatar_stepsize's folder: ours at the curves' step sizes",
    )
    parser.add_argument("--window", type=float, nargs=2, default=(900_000, 1_000_000))
    args = parser.parse_args()
    lo, hi = args.window
    theirs = published(args.figure, lo, hi)
    mine = ours(args.ours, lo, hi)
    out = {"window": [lo, hi], "published": theirs, "ours": mine}
    at_best = {}
    if args.sensitivity:
        sweep = sensitivity(args.sensitivity)
        final = published(args.figure, 4_900_000, 4_990_000)
        best = {game: max(values, key=values.get) for game, values in sweep.items()}
        print("DQN's final return (last 100 episodes at 5M frames) by step size 2^k, the sweep's")
        print("best, and where the learning curve ends: the step size it was drawn at is the one")
        print("whose sweep point is where it ends")
        print("| game | sweep, 2^k: return | best | at 2^-12 (2.5e-4) | the curve's end |")
        print("| --- | --- | ---: | ---: | ---: |")
        for game, values in sweep.items():
            points = ", ".join(f"{k}: {v:.1f}" for k, v in values.items())
            k, at_12 = best[game], values.get(-12, float("nan"))
            print(
                f"| {game} | {points} | 2^{k}: {values[k]:.1f} | {at_12:.1f}"
                f" | {final[game]['DQN']:.1f} |"
            )
        out.update(sweep={g: {str(k): v for k, v in vs.items()} for g, vs in sweep.items()})
        out.update(best=best, curve_end={g: lines["DQN"] for g, lines in final.items()})
        if args.stepsize:
            at_best = ours(
                args.stepsize, lo, hi, suffix={g: stepsize_suffix(k) for g, k in best.items()}
            )
            out.update(ours_at_best=at_best)
            curves = trajectory(args.figure, args.ours, args.stepsize, best)
            out.update(trajectory=curves)
            for game, rows in curves.items():
                k = best[game]
                print(f"{game} over training, by 100k frames (seed means): the published curve,")
                print(f"ours at 2.5e-4 and ours at its curve's step size 2^{k}")
                print(f"| frames | published | ours at 2.5e-4 | ours at 2^{k} |")
                print("| ---: | ---: | ---: | ---: |")
                for end, theirs_, default, at_k in rows:
                    print(f"| {end:,} | {theirs_:.2f} | {default:.2f} | {at_k:.2f} |")
    print(f"training return, frames {lo:,.0f}-{hi:,.0f}: the figure's 30-run mean, ours by seed")
    header = "| game | line | published (read off the figure) | ours, by seed |"
    rule = "| --- | --- | ---: | --- |"
    if at_best:
        header += " ours at the curve's step size, by seed |"
        rule += " --- |"
    print(header)
    print(rule)
    for game, lines in theirs.items():
        for line, value in lines.items():
            row = (
                f"| {game} | {line} | {value:.1f} | {_by_seed(mine.get(game, {}).get(line, []))} |"
            )
            if at_best:
                row += f" {_by_seed(at_best.get(game, {}).get(line, []))} |"
            print(row)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
