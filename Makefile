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

# Until the daemon exists: validate the profile and show the model on it.
run: install
	$(BIN)/cdpr-gateway profile check $(PROFILE)
	$(BIN)/cdpr-gateway kin ik --profile $(PROFILE) --pose 0.2,0.1,1.1,0,0,0.05
	$(BIN)/cdpr-gateway kin td --profile $(PROFILE) --pose 0.2,0.1,1.1,0,0,0.05
	$(BIN)/cdpr-gateway kin wfw --profile $(PROFILE) --pose 0.2,0.1,1.1,0,0,0.05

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
