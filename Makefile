# Two entry points (see README): `make demo` runs the paper's example beside the minimum-time motion,
# `make test` runs the test suite. Both create the virtual environment first.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
OUT ?= out

.PHONY: setup demo test test-quick docs validate campaign robustness robustness-boundary robustness-physical robustness-physical-grid closed-loop reproduce bench lint wheel-check clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	MUJOCO_GL=egl $(BIN)/sphere-rotors demo --out $(OUT)/demo

# On every core (pytest-xdist); tests sharing a module-scoped fixture stay on one worker (see
# tests/conftest.py), so that the fixture is computed once.
test: $(STAMP)
	MUJOCO_GL=egl $(BIN)/python -m pytest -q -n auto --dist loadgroup

# The development loop: the suite without the tests marked slow (over about a second each on a
# loaded 2-core machine) or browser. `make test` (and CI) runs them all.
test-quick: $(STAMP)
	MUJOCO_GL=egl $(BIN)/python -m pytest -q -n auto --dist loadgroup -m "not slow and not browser"

# The documentation site (docs/, mkdocs.yml) into $(OUT)/site: the API reference from the
# docstrings, the CLI and option references from the code, the notebooks executed. Strict: any
# warning fails the build.
DOCS_STAMP := $(VENV)/.docs-installed
$(DOCS_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,docs]'
	touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)
	DISABLE_MKDOCS_2_WARNING=true NO_MKDOCS_2_WARNING=1 MUJOCO_GL=egl \
	  SPHERE_ROTORS_EXAMPLE_OUT=$(abspath $(OUT))/docs-notebook \
	  $(BIN)/mkdocs build --strict --site-dir $(abspath $(OUT))/site

validate: $(STAMP)
	MUJOCO_GL=egl $(BIN)/sphere-rotors validate --out $(OUT)/validation

reproduce: $(STAMP)
	$(BIN)/python scripts/reproduce_paper.py --out $(OUT)/reproduction

bench: $(STAMP)
	$(BIN)/python scripts/bench_planner.py --no-fail
	$(BIN)/python scripts/bench_reach.py --no-fail
	MUJOCO_GL=egl $(BIN)/python scripts/bench_playback.py --no-fail
	MUJOCO_GL=egl $(BIN)/python scripts/bench_feedback.py --no-fail
	MUJOCO_GL=egl $(BIN)/python scripts/bench_render.py --no-fail
	MUJOCO_GL=egl $(BIN)/python scripts/bench_campaign.py --no-fail

campaign: $(STAMP)
	MUJOCO_GL=egl $(BIN)/sphere-rotors campaign example --out $(OUT)/campaigns/example

# The robustness study of issue 17 (200 closed-loop cases under faults; hours on 2 cores).
# It resumes where it stopped: run it again to finish, or add LIMIT=N for N more cases.
robustness: $(STAMP)
	MUJOCO_GL=egl $(BIN)/sphere-rotors campaign robustness --out $(OUT)/campaigns/robustness $(if $(LIMIT),--limit $(LIMIT))

# Where its success falls off: command noise x push on a grid beyond the nominal levels (36 cases).
robustness-boundary: $(STAMP)
	MUJOCO_GL=egl $(BIN)/sphere-rotors campaign robustness_boundary --out $(OUT)/campaigns/robustness_boundary $(if $(LIMIT),--limit $(LIMIT))

# The closed loop at a real robot's fault levels (issue 34; 200 cases, docs/guide/physical-campaign.md),
# and its fall-off grids (attitude noise x CoM offset, attitude noise x lag; 48 cases each).
robustness-physical: $(STAMP)
	MUJOCO_GL=egl $(BIN)/sphere-rotors campaign robustness_physical --out $(OUT)/campaigns/robustness_physical $(if $(LIMIT),--limit $(LIMIT))

robustness-physical-grid: $(STAMP)
	MUJOCO_GL=egl $(BIN)/sphere-rotors campaign robustness_physical_com --out $(OUT)/campaigns/robustness_physical_com $(if $(LIMIT),--limit $(LIMIT))
	MUJOCO_GL=egl $(BIN)/sphere-rotors campaign robustness_physical_lag --out $(OUT)/campaigns/robustness_physical_lag $(if $(LIMIT),--limit $(LIMIT))

# The closed loop on the cases of issue 17 (default planner options), one row per case.
closed-loop: $(STAMP)
	MUJOCO_GL=egl $(BIN)/python scripts/measure_closed_loop.py

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy sphere_rotors

# A normal (wheel) install in a clean venv, used from an unrelated folder: the model must ship.
# First without extras (plan, play --no-video, validate one scenario; the commands that need an
# extra exit 2 naming it), then with the extras added to the same venv.
WHEEL_DIR := $(OUT)/wheel-check
wheel-check: $(STAMP)
	rm -rf $(WHEEL_DIR) && mkdir -p $(WHEEL_DIR)/elsewhere
	$(BIN)/python -m pip wheel --quiet --no-deps . -w $(WHEEL_DIR)/dist
	$(PYTHON) -m venv $(WHEEL_DIR)/venv
	$(WHEEL_DIR)/venv/bin/python -m pip install --quiet $(WHEEL_DIR)/dist/*.whl
	cd $(WHEEL_DIR)/elsewhere && ../venv/bin/sphere-rotors --version \
	  && ../venv/bin/python -c "import importlib.util as u, sys; \
	       found = [m for m in ('sympy', 'dask', 'distributed', 'mediapy', 'imageio_ffmpeg', 'bokeh') if u.find_spec(m)]; \
	       sys.exit(f'installed without extras, yet found {found}' if found else 0)" \
	  && ../venv/bin/python -c "from sphere_rotors.simulation.mjcf import robot_spec, compile_model; compile_model(robot_spec(k=4))" \
	  && ../venv/bin/sphere-rotors plan paper_k2.5 --json > plan.json \
	  && MUJOCO_GL=egl ../venv/bin/sphere-rotors play large_heading --no-video --no-progress --out play \
	  && test -s play/recording.rrd && test -s play/report.json \
	  && MUJOCO_GL=egl ../venv/bin/sphere-rotors validate large_heading --out validation
	cd $(WHEEL_DIR)/elsewhere && for cmd in "analyze --state 0,0,0,0,0:symbolic" \
	    "play large_heading --no-progress --out video:video" "campaign example --out c:campaign"; do \
	  rc=0; MUJOCO_GL=egl ../venv/bin/sphere-rotors $${cmd%:*} 2> err.txt || rc=$$?; \
	  if [ $$rc -ne 2 ] || ! grep -q "'$${cmd##*:}' extra" err.txt; then \
	    echo "wheel-check: '$${cmd%:*}' without extras gave exit $$rc:"; cat err.txt; exit 1; fi; \
	done; test ! -e video && test ! -e c
	$(WHEEL_DIR)/venv/bin/python -m pip install --quiet "$$(ls $(WHEEL_DIR)/dist/*.whl)[video,campaign,symbolic]"
	cd $(WHEEL_DIR)/elsewhere && ../venv/bin/python -c "from sphere_rotors.extras import require; \
	       [require(x) for x in ('video', 'campaign', 'symbolic')]" \
	  && ../venv/bin/sphere-rotors analyze --state 0,0,0,0,0 --json > analyze.json

clean:
	rm -rf $(OUT) .pytest_cache
