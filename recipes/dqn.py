"""DQN recipe: ``python recipes/dqn.py task=Acrobot-v1 replay.strategy=cp seed=3``."""

import hydra

from chapter_trl.algos.dqn import make_agent
from chapter_trl.loop import train


@hydra.main(config_path="config", config_name="dqn", version_base="1.3")
def main(cfg):
    summary = train(cfg, make_agent, action="discrete")
    state = "converged" if summary["converged"] else "did not converge"
    print(
        f"{cfg.task} {state}: episode {summary['episodes_to_convergence']}, "
        f"env step {summary['steps_to_convergence']}, "
        f"confirmed mean {summary['confirm_mean']}, "
        f"wall {summary['wall_time_s']:.0f}s\nrun folder: {summary['run_dir']}"
    )


if __name__ == "__main__":
    main()
