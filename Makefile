# Two commands do all the set-up on a fresh machine:
#   make run    the main job
#   make test   the test suite (what CI runs)
# Each creates .venv on first use and installs the project into it.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
# Real-time processes must not let OpenBLAS spin threads on the 2 cores (physics notes).
export OPENBLAS_NUM_THREADS := 1
export MPLBACKEND := Agg

.PHONY: run sweep test test-slow bench clean-cache clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[test]'
	touch $(STAMP)

# The main job: plant, flight controller and recorder as three processes, the default scenario
# (combined disturbances, with control, realtime), summary on stdout, files under runs/<run id>/.
run: $(STAMP)
	$(BIN)/drogue-hil run

sweep: $(STAMP)
	$(BIN)/drogue-hil equilibrium --config configs/validation_ro2010.toml --sweep --plot runs/equilibrium_sweep.png

test: $(STAMP)
	$(BIN)/python -m pytest

test-slow: $(STAMP)
	$(BIN)/python -m pytest -m slow

bench: $(STAMP)
	$(BIN)/python benchmarks/plant_step.py --json
	$(BIN)/python benchmarks/plant_disturbed.py --json
	$(BIN)/python benchmarks/turbulence.py
	$(BIN)/python benchmarks/closed_loop.py --json
	$(BIN)/python benchmarks/controller_law.py --json
	$(BIN)/python benchmarks/zenoh_rtt.py --json
	$(BIN)/python benchmarks/link.py --json
	$(BIN)/python benchmarks/telemetry.py --json
	$(BIN)/python benchmarks/point_location.py --json --skip-big

# numba's cache does not notice edits in functions called across modules.
clean-cache:
	find . -name $(VENV) -prune -o \( -name '*.nbi' -o -name '*.nbc' \) -exec rm -f {} +

clean: clean-cache
	rm -rf $(VENV) runs .pytest_cache
