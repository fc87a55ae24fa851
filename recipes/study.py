"""A study: the script form of ``python -m chapter_trl.recipes.study`` (same arguments)."""

from chapter_trl.recipes.study import main

if __name__ == "__main__":
    main()
