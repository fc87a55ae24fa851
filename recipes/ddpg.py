"""DDPG / TD3 recipe: ``python recipes/ddpg.py task=Pendulum-v1 algo=td3 replay.strategy=cp``."""

import hydra

from chapter_trl.algos.ddpg import make_agent
from chapter_trl.config import with_tuned
from chapter_trl.loop import train
from chapter_trl.runlog import summary_line


@hydra.main(config_path="config", config_name="ddpg", version_base="1.3")
def main(cfg):
    cfg = with_tuned("ddpg", cfg)  # the task's tuned hyperparameters, under the command line
    print(summary_line(train(cfg, make_agent, action="continuous")))


if __name__ == "__main__":
    main()
