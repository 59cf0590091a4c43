# Two commands do all the set-up on a fresh machine:
#   make run    the main job
#   make test   the test suite (what CI runs)
# Each creates .venv on first use and installs the project into it.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
# Real-time processes must not let OpenBLAS spin threads on the 2 cores (docs/physics.md).
export OPENBLAS_NUM_THREADS := 1
export MPLBACKEND := Agg

.PHONY: run sweep validate test test-slow test-realtime test-stress bench clean-cache clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[test]'
	touch $(STAMP)

# The main job: plant, flight controller and recorder as three processes, the default scenario
# (combined disturbances, with control, realtime), summary on stdout, files under runs/<run id>/.
run: $(STAMP)
	$(BIN)/drogue-hil run

# The validation figures of the paper and physics profiles (README, Validation), to docs/validation/.
validate: $(STAMP)
	$(BIN)/drogue-hil validate --out docs/validation

sweep: $(STAMP)
	$(BIN)/drogue-hil equilibrium --config configs/validation_ro2010.toml --sweep --plot runs/equilibrium_sweep.png

# Two workers, one test file each at a time (module fixtures built once); see README "What make test
# checks". The kernels are compiled once first: on a fresh clone both workers would compile them at once.
test: $(STAMP)
	$(BIN)/python tools/warm_kernels.py
	$(BIN)/python -m pytest -n 2 --dist loadfile

test-slow: $(STAMP)
	$(BIN)/python -m pytest -m slow

# Wall-clock assertions (latency, jitter, deadlines, scheduling): they depend on how busy the
# machine is, so they are kept out of `make test`.
test-realtime: $(STAMP)
	$(BIN)/python -m pytest -m realtime

# The default suite 3 times back to back while two busy processes load both cores (started and
# stopped here): the determinism check of the suite CI runs.
test-stress: $(STAMP)
	tools/test-stress.sh 3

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
	$(BIN)/python benchmarks/campaign.py --json

# numba's cache does not notice edits in functions called across modules.
clean-cache:
	find . -name $(VENV) -prune -o \( -name '*.nbi' -o -name '*.nbc' \) -exec rm -f {} +

clean: clean-cache
	rm -rf $(VENV) runs .pytest_cache
