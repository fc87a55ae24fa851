"""``python -m chapter_trl.report <study folder>``."""

from chapter_trl.report import main

main()
