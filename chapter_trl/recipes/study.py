"""A study, run as one hydra multirun: ``python recipes/study.py study=paper`` (or
``python -m chapter_trl.recipes.study``, ``chapter-trl-study`` once installed).

Each job is one (seed, cell, strategy) of the study's sweep
(``chapter_trl/conf/study/<name>.yaml``); hydra's launcher runs them: ``hydra/launcher=local``
(joblib, 2 at a time: the default), ``slurm`` (submitit), ``ray_cluster`` (Ray). Running the
same command again skips finished runs and resumes interrupted ones from their checkpoints.
``python -m chapter_trl.report <study.dir>`` reports it.
"""

import sys

import hydra

from chapter_trl.config import ConfigError
from chapter_trl.study import past, run_job, start_deadline, stop_on_signals, stopping


def main():
    """The sweep; a stop signal (SIGTERM, Ctrl-C) lets the running runs checkpoint, starts no
    other, and ends the study with status 1 (the same command resumes it). ``start_before=``
    a time starts no job from then on and lets the running ones finish (status 0)."""
    check_launcher_overrides(sys.argv[1:])
    start_before = check_start_before(sys.argv[1:])
    stop_on_signals()
    sweep()
    if stopping():
        sys.exit("the study was stopped by a signal; the same command resumes it")
    if past(start_before):
        print(
            f"start_before={start_before}: no job started after it; the same command with a "
            "later start_before (or none) runs the rest",
            flush=True,
        )


def check_launcher_overrides(args: list[str]) -> None:
    """What hydra's launcher would only reject after the sweep starts, with a raw error:
    ``hydra.launcher.n_jobs=0`` (joblib: a positive count, or -1 for every core)."""
    for value in override_values(args, "hydra.launcher.n_jobs"):
        try:
            ok = int(value) != 0
        except ValueError:
            ok = False
        if not ok:
            sys.exit(
                f"error: hydra.launcher.n_jobs={value!r} is not allowed; it must be a "
                "positive number of jobs at a time (or -1: one per core)"
            )


def check_start_before(args: list[str]) -> str | None:
    """The ``start_before=`` of the command line (its last), checked before any job starts."""
    values = override_values(args, "start_before")
    value = None if not values or values[-1] in ("", "null") else values[-1].strip("'\"")
    if value is not None:
        try:
            start_deadline(value)
        except ConfigError as err:
            sys.exit(f"error: {err}")
    return value


def override_values(args: list[str], key: str) -> list[str]:
    """The values the command line gives ``key``, in order (``key=``, ``+key=``, ``++key=``)."""
    values = []
    for arg in args:
        name, _, value = arg.lstrip("+~").partition("=")
        if name == key:
            values.append(value)
    return values


@hydra.main(config_path="../conf", config_name="study", version_base="1.3")
def sweep(cfg):
    stop_on_signals()  # in this job's process: a joblib worker, or the launching process itself
    try:
        line = run_job(cfg.study, cfg.cell, cfg.strategy, cfg.seed, cfg.start_before)
    except Exception as err:
        # hydra's launchers keep a failed job's error until the sweep ends: say it now
        print(
            f"{cfg.cell} {cfg.strategy} seed {cfg.seed}: FAILED: {type(err).__name__}: {err} "
            "(the other jobs go on; the study ends with this error)",
            file=sys.stderr,
            flush=True,
        )
        raise
    print(line, flush=True)
    return line


if __name__ == "__main__":
    main()
