# The two commands of the README: `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin

.PHONY: run test install bench

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

install: $(BIN)/python
	$(BIN)/pip install -q -e '.[dev]'

# Install, then run the offline demo: train a short sequence and write frames to ./demo-out.
run: install
	$(BIN)/python -m bench.demo --out demo-out

test: install
	bash scripts/ensure-services.sh
	$(BIN)/python -m pytest

bench: install
	$(BIN)/python -m bench.quality
