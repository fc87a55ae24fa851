"""DQN recipe: ``python -m chapter_trl.recipes.dqn task=Acrobot-v1 replay.strategy=cp seed=3``
(or ``python recipes/dqn.py ...`` in the repository, or ``chapter-trl-dqn ...`` once installed)."""

import hydra

from chapter_trl.algos.dqn import make_agent
from chapter_trl.recipes import run


@hydra.main(config_path="../conf", config_name="dqn", version_base="1.3")
def main(cfg):
    run("dqn", cfg, make_agent)


if __name__ == "__main__":
    main()
