"""The recipes' hydra entry points, inside the package so that an installed wheel runs them:
``python -m chapter_trl.recipes.dqn`` (or ``chapter-trl-dqn``), ``ddpg``, ``study``. Their
configs are ``chapter_trl/conf``; ``recipes/*.py`` in the repository are the same, as scripts."""

import os
import shlex
import sys

from chapter_trl.config import with_tuned
from chapter_trl.loop import train
from chapter_trl.runlog import summary_line
from chapter_trl.schema import register

register()  # the config schemas, before hydra composes a recipe's config


def run(name: str, cfg, make_agent) -> None:
    """A recipe's main: the task's tuned hyperparameters under the command line, train, print
    when it converged and where the run folder is. A bad value (ValueError, named by the
    check that found it) or a non-finite loss ends the command with that one message and
    status 1 (``HYDRA_FULL_ERROR=1`` shows the traceback); a run stopped by a signal says at
    which frame, and the command that resumes it, with status 1."""
    try:
        cfg = with_tuned(name, cfg)
        summary = train(cfg, make_agent)
    except (ValueError, FloatingPointError) as err:
        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        sys.exit(f"error: {err}")
    print(summary_line(summary))
    if summary["stopped_early"]:
        sys.exit(
            f"stopped by a signal at frame {summary['frames']}; resume with: "
            f"{resume_command(summary['run_dir'])}"
        )


def resume_command(run_dir: str) -> str:
    """This command line again, continuing the run in ``run_dir`` (``resume=<run_dir>``)."""
    from hydra.core.hydra_config import HydraConfig

    overrides = [o for o in HydraConfig.get().overrides.task if not o.startswith("resume=")]
    # a script (recipes/dqn.py, or python -m's module file) runs under python; a console
    # script (chapter-trl-dqn) is its own command
    command = ["python", sys.argv[0]] if sys.argv[0].endswith(".py") else [sys.argv[0]]
    return " ".join([*command, *map(shlex.quote, overrides), shlex.quote(f"resume={run_dir}")])
