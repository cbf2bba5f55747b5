# Two commands matter: `make run` and `make test`. Both create .venv and install on demand.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
PROFILE ?= profiles/ipanema1.yaml

.PHONY: install run test soak lint format bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

# The daemon on the IPAnema profile with the embedded emulator, zenoh on loopback. Gateway
# and emulator share one core in this process: the daemon rehearses its tick first and runs
# at the highest rate (the profile's or below) that leaves 40 % of the period free at p99
# and that the profile's buses carry (the start line says which and why). Ctrl-C stops it
# in a controlled way.
run: install
	$(BIN)/cdpr-gateway run --profile $(PROFILE) --state-every 5 \
		--zenoh-listen tcp/127.0.0.1:7447

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: install
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

# The lockstep tests (simulated clock, deterministic) on two workers, then the ones on a
# real clock (daemons, sockets, latency) alone, so that no worker steals their core.
test: install lint
	$(BIN)/python -m pytest -n 2 -m 'not long and not realtime'
	$(BIN)/python -m pytest -m 'realtime and not long'

# The long false-positive soak (10 simulated minutes of nominal motion), the 20-move tours
# of every shipped robot (plain, with overruns, with a payload), the slow fault scenarios
# (creep over a minute), homing over 20 seeds and the held-out poses before and after a
# calibration, not in make test.
soak: install
	$(BIN)/python -m pytest -m long tests/test_soak.py tests/test_fault_library.py tests/test_tour.py \
		tests/test_commission.py

bench: install
	$(BIN)/cdpr-gateway bench model --profile $(PROFILE)

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache .hypothesis
