"""DDPG / TD3: the script form of ``python -m chapter_trl.recipes.ddpg`` (same arguments)."""

from chapter_trl.recipes.ddpg import main

if __name__ == "__main__":
    main()
