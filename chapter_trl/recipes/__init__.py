"""The recipes' hydra entry points, inside the package so that an installed wheel runs them:
``python -m chapter_trl.recipes.dqn`` (or ``chapter-trl-dqn``), ``ddpg``, ``study``. Their
configs are ``chapter_trl/conf``; ``recipes/*.py`` in the repository are the same, as scripts."""

# importing chapter_trl.config registers the config schemas, before hydra composes a recipe's
from chapter_trl.config import with_tuned
from chapter_trl.loop import train
from chapter_trl.runlog import summary_line


def run(name: str, cfg, make_agent, action: str) -> None:
    """A recipe's main: the task's tuned hyperparameters under the command line, train, print
    when it converged and where the run folder is."""
    cfg = with_tuned(name, cfg)
    print(summary_line(train(cfg, make_agent, action=action)))
