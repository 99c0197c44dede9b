# IAGF-SA — the two Quick-start commands (README) and their helpers.
# Every target installs what it needs into .venv first, so a fresh clone needs only Python 3.11.
# The Dockerfile runs the same install steps (tests/test_packaging.py checks they stay identical).

PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
HOST   ?= 127.0.0.1
PORT   ?= 8080
DIMS   ?= 2

.PHONY: install install-test chromium postgresql run test test-busy soak smoke bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# Runtime install: what `make run` needs, without torch (only training and the parity tests use it).
$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e .
	$(BIN)/python -c 'import app.session.loop_warm'  # compile the torque and ACT kernels into their cache once
	touch $@

# Test install: the test extra pulls the train extra, torch==2.13.0 (pyproject.toml), the CPU
# build these machines carry.
$(VENV)/.installed-test: $(VENV)/.installed
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $@

install: $(VENV)/.installed

install-test: $(VENV)/.installed-test chromium postgresql

# Debian's chromium for the browser tests (Playwright cannot download a browser here).
chromium:
	@command -v chromium >/dev/null 2>&1 || { \
	  echo "installing Debian chromium (apt)"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; }

# Debian's PostgreSQL server binaries, so the storage tests also run against a real PostgreSQL
# (the suite starts its own throwaway server on a loopback port; it never uses a system one).
postgresql:
	@ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || { \
	  echo "installing Debian postgresql (apt)"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql >/dev/null; }

run: install
	$(BIN)/iagf-sa serve --host $(HOST) --port $(PORT) --dims $(DIMS)

test: install-test
	$(BIN)/python -m pytest -q

# The suite on a busy machine: two CPU-bound processes run beside it and stop with it.
test-busy: install-test
	@$(BIN)/python -c 'while True: pass' & a=$$!; $(BIN)/python -c 'while True: pass' & b=$$!; \
	  echo "test-busy: CPU-bound processes $$a $$b beside the suite"; \
	  status=0; $(BIN)/python -m pytest -q || status=$$?; kill $$a $$b; exit $$status

# Not in CI: 8 browser-less clients, connect/reset storms and slow clients against a served
# app for SOAK_SECONDS, then the server's sessions, threads, memory and open files must be
# back to their baseline (benchmarks/soak.py prints the figures).
SOAK_SECONDS ?= 600
soak: install-test
	$(BIN)/python -m benchmarks.soak --seconds $(SOAK_SECONDS)

smoke: install
	$(BIN)/iagf-sa smoke

bench: install
	$(BIN)/python -m benchmarks

clean:
	rm -rf $(VENV) build *.egg-info
