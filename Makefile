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
# reliability figures come from their full runs: pytest -m slow). Two pytest-xdist workers: a
# serial run left the two cores idle 41% of the time (services starting, waits on leases and
# timeouts), which the other worker fills. The default suite goes out a file at a time, so
# that a file's trained fixtures are made once; the slow tests one at a time, since one file
# holds most of them. One thread per worker: two workers of two threads each on two cores made
# the training tests 5-8x slower.
WORKERS := -n 2
ONE_THREAD := OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
test: install-dev
	bash scripts/ensure-services.sh
	bash scripts/ensure-debian.sh chromium chromium
	bash scripts/ensure-debian.sh blender blender python3-numpy
	$(ONE_THREAD) $(BIN)/python -m pytest $(WORKERS) --dist loadfile
	$(ONE_THREAD) FOURDEFORM_CHAOS_KILLS=8 FOURDEFORM_FUZZ_EXAMPLES=25 \
		$(BIN)/python -m pytest $(WORKERS) --dist load -m slow tests/test_chaos.py tests/test_fuzz.py

bench: install-dev
	$(BIN)/python -m bench.quality
