"""The recipes' hydra entry points, inside the package so that an installed wheel runs them:
``python -m chapter_trl.recipes.dqn`` (or ``chapter-trl-dqn``), ``ddpg``, ``study``. Their
configs are ``chapter_trl/conf``; ``recipes/*.py`` in the repository are the same, as scripts."""
