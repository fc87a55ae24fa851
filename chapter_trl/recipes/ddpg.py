"""DDPG / TD3 recipe: ``python -m chapter_trl.recipes.ddpg task=Pendulum-v1 algo=td3``
(or ``python recipes/ddpg.py ...``, or ``chapter-trl-ddpg ...`` once installed)."""

import hydra

from chapter_trl.algos.ddpg import make_agent
from chapter_trl.recipes import run


@hydra.main(config_path="../conf", config_name="ddpg", version_base="1.3")
def main(cfg):
    run("ddpg", cfg, make_agent)


if __name__ == "__main__":
    main()
