# The two set-up commands of the README: `make run` and `make test`. Both build .venv first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PEER_VENV := .venv-brax-peer

.PHONY: run test test-long lint test-fast bench bench-peer report clean

$(STAMP): pyproject.toml requirements.lock
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q -r requirements.lock
	$(BIN)/python -m pip install -q --no-deps -e .
	touch $(STAMP)

# The embedded default study end to end: the smoke suite (every agent, expansion, model and run
# kind at tiny budgets; minutes on 2 CPU cores, resumed if run again), then its report, whose
# HTML page's path is the last line printed.
run: $(STAMP)
	$(BIN)/vebench run smoke --scale smoke --out results/smoke
	$(BIN)/vebench report results/smoke --out reports/smoke

# The committed reproduction's report (reports/cpu/) and the README's results block, from the
# committed store results/cpu/ (regenerate after adding results; a test checks they agree).
report: $(STAMP)
	$(BIN)/vebench report results/cpu --out reports/cpu --readme README.md

# Test processes (pytest-xdist): each takes whole test files, so a module's compiled programs
# are shared by its tests; 2 on CI's 2 cores (about 1-3 GB of memory each). The 25 slowest
# tests are listed at the end, so a CI log says where its time went.
TEST_WORKERS ?= 2
PYTEST := $(BIN)/python -m pytest -q -ra -n $(TEST_WORKERS) --dist loadfile --durations=25

# Lint and format checks (ruff, configured in pyproject.toml), then all tests, the slow learning
# check and one real-Slurm test included (it starts a single-node Slurm here, as root, or is
# skipped saying why); the tests of minutes are `make test-long`.
test: lint
	$(PYTEST) -m "not long"

# The tests of minutes (`.ci/run` calls it; one process, so they share one Slurm cluster): a
# real-Slurm scancel mid-run and a job at its time limit (checkpoint, requeue, resume), each
# compared with a local run; the smoke suite end to end from an empty compilation cache (every
# metric of every run, then its report) and through Slurm beside it, compared with it.
test-long: $(STAMP)
	$(BIN)/python -m pytest -q -ra -s --durations=10 -m long tests/test_slurm.py tests/test_smoke_suite.py

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

# Unit tests only (no learning check).
test-fast: $(STAMP)
	$(PYTEST) -m "not slow and not long"

$(PEER_VENV)/.installed: bench/requirements-brax-peer.txt
	test -x $(PEER_VENV)/bin/python || $(PYTHON) -m venv $(PEER_VENV)
	$(PEER_VENV)/bin/python -m pip install -q -r bench/requirements-brax-peer.txt
	touch $@

# Throughput benchmark (prints its tables; about 30 minutes on 2 CPU cores): brax's own SAC
# trainer beside it, start-up cold and warm, --jobs 2 against one group at a time and against
# two unplaced processes (bench/jobs.py), the InvertedPendulum column's
# measured and extrapolated time when a cpu-scale store is at results/cpu, and the cost of
# recording a group in a growing store (append vs rebuild, bench/store.py), and how well
# `vebench time` predicts a training run under the same load (bench/timing_accuracy.py).
BENCH_STORE := $(if $(wildcard results/cpu/runs.csv),--store results/cpu)
bench: $(STAMP) $(PEER_VENV)/.installed
	mkdir -p bench/results
	$(PEER_VENV)/bin/python bench/brax_peer.py --seeds 0,1,2 --steps 10000 --json bench/results/brax_peer.json
	$(BIN)/python bench/throughput.py --peer bench/results/brax_peer.json --startup $(BENCH_STORE)
	$(BIN)/python bench/jobs.py
	$(BIN)/python bench/store.py
	$(BIN)/python bench/timing_accuracy.py

clean:
	rm -rf $(VENV) $(PEER_VENV) results/smoke bench/results reports/smoke  # never the committed stores
