"""The experiments' and benchmarks' own logic: the PER and CER papers' small experiments
(experiments/cliffwalk.py, experiments/cer_gridworld.py; their tasks and learners are what the
papers describe, checked on small sizes), throughput.py's resume keys, env_step.py's variants and
actor_saturation.py's cut and probe."""

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "experiments"), str(ROOT / "benchmarks")]

import cer_gridworld  # noqa: E402
import cliffwalk  # noqa: E402


@pytest.mark.parametrize("n", [1, 3, 6])
def test_cliffwalk_memory_holds_every_action_sequence_once(n):
    rows, right = cliffwalk.cliffwalk_memory(n, np.random.default_rng(0))
    assert len(rows) == 2 ** (n + 1) - 2
    assert sum(r for _, _, r, _, _ in rows) == 1.0  # one success among 2^n sequences
    # (s, wrong) once per sequence reaching s with a wrong next action: 2^(n-1-s) times
    for s in range(n):
        wrong = [row for row in rows if row[0] == s and row[1] != right[s]]
        assert len(wrong) == 2 ** (n - 1 - s) and all(row[4] for row in wrong)


def test_cliffwalk_learner_starts_from_the_true_q_error_and_the_oracle_solves_it():
    n = 5
    rng = np.random.default_rng(1)
    rows, right = cliffwalk.cliffwalk_memory(n, rng)
    agent = cliffwalk.Tabular(n, right, rng)
    q, target = np.array(agent.q), np.array(agent.target)
    assert target[n - 1, right[n - 1]] == 1.0 and target[0, right[0]] == agent.gamma ** (n - 1)
    assert agent.loss() == pytest.approx(((q - target) ** 2).mean())
    result = cliffwalk.learn("oracle", n, 0, 1e-3, 10_000)
    uniform = cliffwalk.learn("uniform", n, 0, 1e-3, 1_000_000)
    assert result["solved"] and uniform["solved"] and result["updates"] < uniform["updates"]


def test_gridworld_storage_wraps_and_a_cer_run_completes_episodes():
    storage = cer_gridworld.IndexStorage(3)
    slots = [storage.write() for _ in range(5)]
    assert slots == [0, 1, 2, 0, 1] and len(storage) == 3
    row = cer_gridworld.run("c", 50, 0, grid=4, steps=300, batch=4)
    assert row["wrapped"] and row["episodes"] > 0


def test_throughput_rerun_skips_a_row_that_ran_more_frames_than_planned():
    """Our DQN row ran 20,224 frames of a planned 20,000 (whole batches); keyed on what it ran,
    a rerun never found it and measured it alone against the peers' old rows."""
    import throughput

    plan = {"round": 0, "section": "dqn", "lib": "ours", "n_envs": 1, "frames": 20_000}
    row = {**plan, "frames": 20_224, "planned_frames": 20_000, "fps": 1.0}
    assert throughput.key(row) == throughput.key(plan)
    old_row = {**plan, "frames": 20_224}  # written before planned_frames was stored
    assert throughput.key(old_row) != throughput.key(plan)


def test_throughput_rerun_measures_again_on_another_cpu_kind_of_the_same_name():
    """A row from a Zen 2 (AVX2) is not done on a Zen 5 (AVX-512): both call themselves "AMD
    EPYC", and the report tables them apart; a row from the same CPU, or held to the same ISA,
    is done."""
    import throughput

    zen2 = {"model": "AMD EPYC", "isa": ["avx2"], "torch_capability": "AVX2"}
    zen5 = {"model": "AMD EPYC", "isa": ["avx2", "avx512f"], "torch_capability": "AVX512"}
    plan = {"round": 0, "section": "dqn", "lib": "ours", "n_envs": 1, "frames": 20_000}
    assert throughput.key({**plan, "cpu": zen2}) != throughput.key({**plan, "cpu": zen5})
    assert throughput.key({**plan, "cpu": zen5, "fps": 1.0}) == throughput.key(
        {**plan, "cpu": zen5}
    )
    held = {**plan, "cpu": zen5, "isa": "avx2"}
    assert throughput.key(held) == throughput.key({**held, "fps": 1.0})
    assert throughput.key(held) != throughput.key({**plan, "cpu": zen5})


def test_env_step_compares_the_numpy_goal_step_with_the_torch_one_on_the_same_episodes():
    """benchmarks/env_step.py's Pendulum-v1-goal peer is the same env with its goal functions in
    torch (the class's own left array-generic), and both step the same episodes."""
    import env_step

    envs = env_step.variants("Pendulum-v1-goal")
    ours, torch_goals = envs["ours"], envs["goal functions in torch"]
    assert ours.goals.array_generic and not torch_goals.goals.array_generic
    assert type(ours.goals).array_generic  # the copy changed only the peer's
    actions = np.random.default_rng(0).uniform(-2, 2, (250, 1)).astype(np.float32)
    for env in envs.values():
        assert env_step.steps_per_second(env, actions, seed=0) > 0
    ours.reset(seed=1), torch_goals.reset(seed=1)
    for a in actions[:50]:
        assert ours.step(a)[1] == torch_goals.step(a)[1]


def test_avx2_hold_reaches_torch_and_numpys_openblas():
    """``--isa avx2``'s environment, in a fresh process: torch's kernels dispatch to AVX2, and
    numpy's OpenBLAS runs its Haswell (AVX2) kernels, not the AVX-512 ones CPUID would pick."""
    import subprocess

    import throughput

    from chapter_trl.machine import cpu_info

    if "avx2" not in cpu_info()["isa"]:
        pytest.skip("no AVX2 on this CPU")
    probe = (
        "import torch\n"
        "from chapter_trl.algos import openblas\n"
        "print(torch.backends.cpu.get_cpu_capability(), openblas.core_name())\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe],
        env=throughput.worker_env("ours", "avx2"),
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    assert out == ["AVX2", "Haswell"]


def test_actor_saturation_cuts_a_study_run_and_reads_a_saturated_actor_and_pers_mass(tmp_path):
    """experiments/actor_saturation.py: the cut config keeps the full run's beta schedule, and
    the probe reads an actor pushed past tanh's range (every action at -1, derivative 0) and the
    flags' share of PER's sampling mass, (p + eps)^alpha summed, from the restored run."""
    import actor_saturation as sat
    import torch
    from omegaconf import OmegaConf

    from chapter_trl.algos.ddpg import make_agent
    from chapter_trl.loop import expected_updates, train

    study = sat.study_run("p", 0)
    cfg = sat.opening_config(study, 320, tmp_path / "p")
    full = OmegaConf.load(study / "config.yaml")
    assert cfg.total_frames == 320 and cfg.replay.beta_steps == expected_updates(full) > 290_000
    train(cfg, make_agent)
    run = sat.restore(cfg)
    try:
        n = len(run.rb)
        assert n == 320
        linear = [
            m for m in run.agent.loss.actor_network.modules() if isinstance(m, torch.nn.Linear)
        ]
        with torch.no_grad():
            linear[-1].weight.zero_()
            linear[-1].bias.fill_(-20.0)
        flags = torch.tensor([3, 7])
        run.rb.storage._storage["next", "terminated"][flags] = True
        run.rb.update_priority(torch.arange(n), torch.ones(n))
        run.rb.update_priority(flags, torch.full((2,), 10.0))
        out = sat.probe(run)
    finally:
        sat.close(run)
    assert out["saturated"] == 1.0 and out["pre_tanh_positive"] == 0.0
    assert out["pre_tanh_abs_median"] == 20.0 and out["tanh_grad_median"] == 0.0
    alpha, eps = cfg.replay.alpha, cfg.replay.eps
    flag_mass = 2 * (10 + eps) ** alpha
    share = flag_mass / (flag_mass + (n - 2) * (1 + eps) ** alpha)
    assert out["flag_transitions"] == 2 and out["flag_buffer_share"] == pytest.approx(2 / n, 1e-3)
    assert out["flag_priority_share"] == pytest.approx(share, rel=2e-3)


def test_minatar_reference_reads_their_log_and_averages_our_episodes_as_they_do(tmp_path):
    """Their script's "Avg return" is ``avg = 0.99 avg + 0.01 G`` over episodes from 0, logged
    with the frame count; ours is the same average over our episodes that end by that frame."""
    import minatar_reference

    log = tmp_path / "asterix.log"
    log.write_text(
        "Cuda available?: False\n"
        "INFO:root:Episode 2 | Return: 1.0 | Avg return: 0.02 | Frame: 30 | Time per frame: 0.002\n"
        "INFO:root:Episode 3 | Return: 0.0 | Avg return: 0.02 | Frame: 70 | Time per frame: 0.002\n"
    )
    theirs = minatar_reference.read_theirs(log)
    assert theirs == [
        {"episodes": 2, "frame": 30, "avg": 0.02},
        {"episodes": 3, "frame": 70, "avg": 0.02},
    ]
    train = tmp_path / "run" / "logs" / "scalars" / "train"
    train.mkdir(parents=True)
    (train / "episode_return.csv").write_text("1,2.0\n2,1.0\n3,4.0\n")  # episodes of 10, 20, 30
    (train / "episode_length.csv").write_text("1,10\n2,20\n3,30\n")
    first, second = 0.01 * 2.0, 0.99 * 0.01 * 2.0 + 0.01 * 1.0
    ours = minatar_reference.our_average(tmp_path / "run", [5, 10, 45, 60, 61])
    assert ours[:4] == [
        0.0,
        pytest.approx(first),
        pytest.approx(second),
        pytest.approx(second * 0.99 + 0.04),
    ]
    assert ours[4] is None  # past the run's last episode


def test_minatar_reference_runs_their_script_with_our_frames_and_without_replay(tmp_path):
    """``run_theirs`` runs a copy of their script with its ``NUM_FRAMES`` set to ours, one
    thread, and passes their ``-r`` (no replay buffer) only with ``replay_off``."""
    import minatar_reference

    script = tmp_path / "dqn.py"
    script.write_text(
        "import os, sys\n"
        "NUM_FRAMES = 5000000\n"
        "print('Episode 1 | Return: 1.0 | Avg return: 0.01 | Frame:', NUM_FRAMES,"
        " '| argv', ' '.join(sys.argv[1:]), '| threads', os.environ['OMP_NUM_THREADS'])\n"
    )
    for replay_off in (False, True):
        log = tmp_path / f"breakout-{replay_off}.log"
        minatar_reference.run_theirs(script, "breakout", 1234, log, replay_off=replay_off)
        text = log.read_text()
        assert minatar_reference.read_theirs(log) == [{"episodes": 1, "frame": 1234, "avg": 0.01}]
        assert ("-v -r |" in text) is replay_off and "-g breakout" in text
        assert "| threads 1" in text


def _figure_laid_out_as_theirs(path, draw, y_ticks, x_ticks=None) -> None:
    """A figure laid out as MinAtar's (two plots above, three below, each with its y ticks):
    ``draw[game][line]`` is a function of x drawn in the line's colour; the x axis is frames
    0-5M (in millions) or, with ``x_ticks``, those ticks with a margin of one either side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import minatar_published as mp

    fig = plt.figure(figsize=(15, 8), dpi=200)
    boxes = [(0.2, 0.6), (0.5, 0.6), (0.05, 0.1), (0.4, 0.1), (0.75, 0.1)]
    for game, (left, bottom) in zip(mp.GAMES, boxes):
        ax = fig.add_axes((left, bottom, 0.22, 0.28))
        lo, hi, ticks = (
            (0, 5, range(6))
            if x_ticks is None
            else (x_ticks[game][0] - 1, x_ticks[game][-1] + 1, x_ticks[game])
        )
        x = np.linspace(lo, hi, 2001)
        for line, (colour, _) in mp.LINES.items():
            ax.plot(x, draw[game][line](x), color=np.array(colour) / 255, linewidth=3)
        ax.set_xlim(lo, hi)
        ax.set_xticks(ticks)
        ax.set_yticks(y_ticks[game])
        ax.set_ylim(y_ticks[game][0] - 0.05 * y_ticks[game][-1], 1.05 * y_ticks[game][-1])
        ax.set_title(game)
    fig.savefig(path, dpi=200)
    plt.close(fig)


def _published_figure(path, lines) -> None:
    import minatar_published as mp

    _figure_laid_out_as_theirs(path, lines, mp.Y_TICKS)


def test_minatar_published_reads_the_lines_of_a_figure_laid_out_as_theirs(tmp_path):
    """Each plot's frame and ticks are found in the image and each line's window mean is read
    back within 1% of its axis, per game (a rising line and a flat one); an image without the
    five plots is refused by name."""
    import minatar_published as mp

    top = {g: t[-1] for g, t in mp.Y_TICKS.items()}
    lines = {
        g: {
            "DQN": lambda m, s=top[g]: s * (0.2 + 0.1 * m),  # rising: 0.29-0.30 of the axis
            "DQN without replay": lambda m, s=top[g]: s * 0.05 + 0 * m,
        }
        for g in mp.GAMES
    }
    figure = tmp_path / "curves.png"
    _published_figure(figure, lines)
    read = mp.published(figure, 900_000, 1_000_000)
    assert list(read) == list(mp.GAMES)
    for game in mp.GAMES:
        axis = top[game]
        assert read[game]["DQN"] == pytest.approx(axis * 0.295, abs=0.01 * axis)
        assert read[game]["DQN without replay"] == pytest.approx(axis * 0.05, abs=0.01 * axis)
    # one value at a frame: the line's middle row, mapped by the ticks
    from PIL import Image

    rgb = np.asarray(Image.open(figure).convert("RGB")).astype(int)
    plot = mp.find_plots(rgb)[1]  # Breakout
    assert mp.read_line(rgb, plot, mp.LINES["DQN"][0], 4_000_000) == pytest.approx(
        top["Breakout"] * 0.6, abs=0.01 * top["Breakout"]
    )
    blank = tmp_path / "blank.png"
    Image.new("RGB", (400, 300), "white").save(blank)
    with pytest.raises(ValueError, match="long vertical lines"):
        mp.published(blank, 900_000, 1_000_000)


def test_minatar_published_reads_each_games_step_size_sweep_off_a_sensitivity_figure(tmp_path):
    """The sensitivity figure's DQN line is read at each power of 2 inside its plot, within 1% of
    the axis, by the x ticks found below each frame; the sweep's best is the peak drawn (a
    different one per game); a plot whose x ticks are not the ones the figure labels is refused
    by name."""
    import minatar_published as mp

    peak = {g: ticks[1] for g, ticks in mp.SENSITIVITY_X_TICKS.items()}
    top = {g: t[-1] for g, t in mp.SENSITIVITY_Y_TICKS.items()}
    lines = {
        g: {
            # a tent: 0.8 of the axis at the peak, down 0.1 of it per power of 2
            "DQN": lambda k, p=peak[g], s=top[g]: s * (0.8 - 0.1 * np.abs(k - p)),
            "DQN without replay": lambda k, s=top[g]: s * 0.1 + 0 * k,
        }
        for g in mp.GAMES
    }
    figure = tmp_path / "sensitivity.png"
    _figure_laid_out_as_theirs(figure, lines, mp.SENSITIVITY_Y_TICKS, mp.SENSITIVITY_X_TICKS)
    sweep = mp.sensitivity(figure)
    assert list(sweep) == list(mp.GAMES)
    for game in mp.GAMES:
        ticks = mp.SENSITIVITY_X_TICKS[game]
        # every power of 2 strictly inside the plot's x range (one past each end tick)
        assert list(sweep[game]) == list(range(ticks[0], ticks[-1] + 1))
        for k, value in sweep[game].items():
            want = top[game] * (0.8 - 0.1 * abs(k - peak[game]))
            assert value == pytest.approx(want, abs=0.01 * top[game]), (game, k)
        assert max(sweep[game], key=sweep[game].get) == peak[game]
    wrong = dict(mp.SENSITIVITY_X_TICKS, Breakout=(-12, -11, -10, -9, -8))
    with pytest.raises(ValueError, match="Breakout: 3 x tick marks, the figure labels 5"):
        from PIL import Image

        rgb = np.asarray(Image.open(figure).convert("RGB")).astype(int)
        mp.find_plots(rgb, mp.SENSITIVITY_Y_TICKS, wrong)


def test_minatar_published_sets_runs_at_a_curves_step_size_beside_it_window_by_window(tmp_path):
    """``ours`` with a suffix reads a step-size study's `<game><suffix>` cells by seed, and
    ``trajectory`` gives, per 100k frames, the published curve's window mean beside the seed
    means of the default study's and the step-size study's runs, for the games the step-size
    study has runs of (the others left out)."""
    import minatar_published as mp
    from omegaconf import OmegaConf

    sys.path.insert(0, str(ROOT / "tests"))
    from helpers.study_folders import write_run

    def study(root, cell, returns_by_seed):
        cells = {cell: {"recipe": "dqn", "task": "MinAtar/Breakout", "strategies": ["baseline"],
                        "seeds": len(returns_by_seed), "overrides": []}}  # fmt: skip
        root.mkdir()
        OmegaConf.save(OmegaConf.create({"name": root.name, "cells": cells}), root / "study.yaml")
        for seed, returns in enumerate(returns_by_seed):
            folder = write_run(root, cell, "baseline", seed, converged_at=None,
                               eval_curve=[(1_000_000, 1.0)], threshold=None)  # fmt: skip
            train = folder / "logs" / "scalars" / "train"  # ten episodes of 100k frames
            (train / "episode_length.csv").write_text("".join(f"{i},100000\n" for i in range(10)))
            (train / "episode_return.csv").write_text(
                "".join(f"{i},{r}\n" for i, r in enumerate(returns))
            )

    default, stepsize = tmp_path / "minatar", tmp_path / "minatar_stepsize"
    study(default, "Breakout", [list(range(10)), [k + 2 for k in range(10)]])
    study(stepsize, "Breakout-lr2pow-9", [[3 * k for k in range(10)]])
    best = {"Seaquest": -13, "Breakout": -9, "Asterix": -13, "Freeway": -11, "SpaceInvaders": -12}
    suffix = {g: mp.stepsize_suffix(k) for g, k in best.items()}
    assert mp.ours(stepsize, 900_000, 1_000_000, suffix) == {
        "Seaquest": {"DQN": []},
        "Breakout": {"DQN": [27.0]},
        "Asterix": {"DQN": []},
        "Freeway": {"DQN": []},
        "SpaceInvaders": {"DQN": []},
    }
    lines = {
        g: {"DQN": lambda m: 2 + 2 * m, "DQN without replay": lambda m: 0 * m} for g in mp.GAMES
    }
    figure = tmp_path / "curves.png"
    _published_figure(figure, lines)
    curves = mp.trajectory(figure, default, stepsize, best)
    assert list(curves) == ["Breakout"]
    rows = curves["Breakout"]
    assert [r[0] for r in rows] == [100_000 * (k + 1) for k in range(10)]
    for k, (end, published, at_default, at_best) in enumerate(rows):
        # the line's mean over the window: 2 + 2 * its middle frame, in millions
        assert published == pytest.approx(2 + 2 * (end - 50_000) / 1e6, abs=0.15)
        assert at_default == pytest.approx(k + 1) and at_best == pytest.approx(3 * k)
