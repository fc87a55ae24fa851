# Quick start: `make demo` and `make test` on a fresh clone; both create .venv when it is missing.
PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
SEED ?= 1

.PHONY: demo test lint docs clean

$(VENV)/.installed: pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $@

demo: $(VENV)/.installed
	$(BIN)/python -m chapter_trl dqn task=CartPole-v1 seed=$(SEED) total_frames=200000

test: $(VENV)/.installed
	$(BIN)/python -m pytest -q -n 2 --durations=15

lint: $(VENV)/.installed
	$(BIN)/ruff check chapter_trl tests benchmarks experiments examples docs
	$(BIN)/ruff format --check chapter_trl tests benchmarks experiments examples docs

# the site in site/; read in Chromium where one is installed (Debian's chromium package)
docs: $(VENV)/.installed
	$(BIN)/python -m pip install -q -e '.[docs]'
	$(BIN)/python -m mkdocs build --strict --quiet
	if command -v chromium >/dev/null || command -v chromium-browser >/dev/null; then \
		$(BIN)/python docs/check_site.py --site site; fi

clean:
	rm -rf $(VENV) runs outputs site
