# Two entry points (see README): `make demo` runs the paper's scenario end to end,
# `make test` runs the test suite. Both create the virtual environment first.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
OUT ?= out

.PHONY: setup demo test validate reproduce bench lint clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	MUJOCO_GL=egl $(BIN)/python scripts/run_scenario.py paper_k2.5 --out $(OUT)/paper_k2.5

test: $(STAMP)
	MUJOCO_GL=egl $(BIN)/python -m pytest -q

validate: $(STAMP)
	MUJOCO_GL=egl $(BIN)/sphere-rotors validate --out $(OUT)/validation

reproduce: $(STAMP)
	$(BIN)/python scripts/reproduce_paper.py --out $(OUT)/reproduction

bench: $(STAMP)
	$(BIN)/python scripts/bench_planner.py --no-fail
	$(BIN)/python scripts/bench_reach.py --no-fail
	MUJOCO_GL=egl $(BIN)/python scripts/bench_playback.py --no-fail
	MUJOCO_GL=egl $(BIN)/python scripts/bench_render.py --no-fail

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

clean:
	rm -rf $(OUT) .pytest_cache
