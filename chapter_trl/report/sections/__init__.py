"""The report's sections, one module each; ``chapter_trl.report.write`` puts them in order."""
