site_name: chapter_trl
site_description: Combine experience-replay techniques (CER, PER, HER) with DQN, DDPG/TD3 and SAC on TorchRL
docs_dir: docs
site_dir: site
strict: true
# the site is read from disk as well as served: links end in index.html
use_directory_urls: false
theme:
  name: material
  features: [navigation.sections, content.code.copy]
markdown_extensions:
  - tables
  - admonition
  - toc: {permalink: true}
  - pymdownx.superfences
hooks:
  - docs/hooks.py
# the build's and the browser check's own code, not pages
exclude_docs: |
  *.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options: {show_source: false, show_root_heading: true, heading_level: 2, docstring_style: sphinx}
not_in_nav: |
  /results/**
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Recipes and configuration: recipes.md
  - Configuration keys: configuration.md
  - The replay components: components.md
  - Tasks: tasks.md
  - Studies and reports: studies.md
  - Reproducing the papers: papers.md
  - Speed: speed.md
  - Checkpoints, resuming and errors: checkpoints.md
  - Results and findings:
      - findings.md
      - study=paper: results/paper/report.md
      - study=paper_continuous: results/paper_continuous/report.md
      - study=buffer_size: results/buffer_size/report.md
      - study=weight_norm: results/weight_norm/report.md
      - study=minatar: results/minatar/report.md
      - study=minatar_stepsize: results/minatar_stepsize/report.md
      - study=atari100k: results/atari100k/report.md
  - Python API: api.md
  - Contributing: contributing.md
