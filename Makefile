# Every target sets itself up: a fresh machine needs only python3.11 and make.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install lint test bench swarm compose-up compose-test clean

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found (bftslam needs Python 3.11)"; exit 2; }
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade 'pip>=25.1'
	$(BIN)/python -m pip install -q -e . --group dev
	touch $(STAMP)

install: $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

test: lint
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python -m bftslam.bench

swarm: $(STAMP)
	$(BIN)/bftslam swarm

# The compose swarm on a machine with a Docker Engine and Compose, registry or not: base image,
# wheels, image, then `docker compose up swarm` (deploy/compose-up.sh; docs/deploy.md).
compose-up: $(STAMP)
	PYTHON_BIN=$(BIN)/python deploy/compose-up.sh

# The compose swarm end to end (needs a Docker Engine with Compose; see docs/deploy.md).
compose-test: $(STAMP)
	PYTHON_BIN=$(BIN)/python deploy/compose-test.sh

clean:
	rm -rf $(VENV) .mypy_cache .pytest_cache .ruff_cache build *.egg-info
