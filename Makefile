# maglev-twin: `make run` and `make test` work on a fresh machine with Python 3.11+ and make.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
RIG    ?= balls

.PHONY: run test test-busy docker-test bench lint clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# Re-install whenever pyproject.toml changes. (Not --no-compile, though it halves the install: where
# PYTHONDONTWRITEBYTECODE is set, as on this machine and in many images, every process would then
# compile every module it imports, and the suite took 13 min instead of 9.)
$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[batch]'
	touch $@

$(VENV)/.installed-test: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[batch,test]'
	touch $(VENV)/.installed $@

run: $(VENV)/.installed
	$(BIN)/maglev-twin serve --rig $(RIG)

# The dashboard tests drive Debian's chromium (no browser download).
CHROMIUM := /usr/bin/chromium
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
$(CHROMIUM):
	$(SUDO) apt-get update -qq && $(SUDO) apt-get install -y -qq chromium

# The test files run side by side (pytest-xdist; each file stays on one worker, --dist loadfile, so
# the services and browsers a file shares start once), two workers per core: about half of the
# suite waits on real time (live twins at 1x, loggers, browsers drawing, a router restart), not on
# a core (its CPU time was 13 of the 11.9 minutes with 3 workers on 2 cores). On this project's
# 2-core machine, a fresh clone: 6 min 15 s to 7 min 55 s of tests with 4 workers, 11 min 10 s
# with 3 (before the browser tests were split in three files), 20 min serial. PYTEST_JOBS=0 runs them in this
# one process instead.
PYTEST_JOBS ?= $(shell $(PYTHON) -c 'import os; print(max(2, len(os.sched_getaffinity(0)) * 2))')
PYTEST := $(BIN)/python -m pytest -n $(PYTEST_JOBS) --dist loadfile

test: $(VENV)/.installed-test $(CHROMIUM)
	$(PYTEST)

# The same suite with one CPU hog per core running throughout (tests/busy.py): it must pass as
# `make test` does. Use it on anything that touches timing.
test-busy: $(VENV)/.installed-test $(CHROMIUM)
	$(BIN)/python tests/busy.py -- $(PYTEST)

# The container image and the compose stack, built from this tree and run for real, then checked
# as an operator would (docker/docker_test.py; figures printed at the end). Needs a Docker engine;
# without a registry, also root and debootstrap for a stand-in base from Debian's packages.
docker-test: $(VENV)/.installed-test $(CHROMIUM)
	$(BIN)/python docker/docker_test.py

# Every benchmark once (each also runs alone: python tests/bench/bench_X.py), then one table in the
# terminal and in tests/bench/REPORT.md. About 7 minutes on 2 cores (9 on a busy machine); bench_dashboard drives chromium.
bench: $(VENV)/.installed-test $(CHROMIUM)
	$(BIN)/python tests/bench/report.py

lint: $(VENV)/.installed-test
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) .pytest_cache sim_*.csv
