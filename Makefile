# The two commands of the README: `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin

.PHONY: run test install install-dev bench demo

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

# The service's own dependencies; the tests and benchmarks add the dev extras.
install: $(BIN)/python
	$(BIN)/pip install -q -e .

install-dev: $(BIN)/python
	$(BIN)/pip install -q -e '.[dev]'

# Install, migrate and start the embedded service (API + worker, SQLite, no servers to run).
run: install
	$(BIN)/fourdeform serve --host 127.0.0.1 --port 8000 --data-dir ./fourdeform-data

# Offline demo: train a bending bar and write frames to ./demo-out.
demo: install
	$(BIN)/python -m bench.demo --out demo-out

# The default suite, then bounded runs of the slow chaos and fuzz tests (the README's
# reliability figures come from their full runs: pytest -m slow).
test: install-dev
	bash scripts/ensure-services.sh
	bash scripts/ensure-debian.sh chromium chromium
	bash scripts/ensure-debian.sh blender blender python3-numpy
	$(BIN)/python -m pytest
	FOURDEFORM_CHAOS_KILLS=8 FOURDEFORM_FUZZ_EXAMPLES=25 \
		$(BIN)/python -m pytest -m slow tests/test_chaos.py tests/test_fuzz.py

bench: install-dev
	$(BIN)/python -m bench.quality
