"""DQN: the script form of ``python -m chapter_trl.recipes.dqn`` (same arguments)."""

from chapter_trl.recipes.dqn import main

if __name__ == "__main__":
    main()
