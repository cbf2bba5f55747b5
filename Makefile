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

# The daemon on the IPAnema profile with the embedded emulator, zenoh on loopback. 500 Hz:
# gateway and emulator share one core in this process: the emulator with its drives' side of
# the CAN traffic takes ~0.2 ms per 1 kHz tick (bench sim), the gateway's cycle as much
# (bench cycle), and telemetry and recording come on top. Ctrl-C stops it in a controlled way.
run: install
	$(BIN)/cdpr-gateway run --profile $(PROFILE) --rate 500 --state-every 5 \
		--zenoh-listen tcp/127.0.0.1:7447

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: install
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

test: install lint
	$(BIN)/python -m pytest

# The long false-positive soak (10 simulated minutes of nominal motion), not in make test.
soak: install
	$(BIN)/python -m pytest -m long tests/test_soak.py

bench: install
	$(BIN)/cdpr-gateway bench model --profile $(PROFILE)

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache .hypothesis
