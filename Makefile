# The commands people type. `make demo` and `make test` each do all the set-up they need.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
SHELL   := /bin/bash
HOST    ?= 127.0.0.1
PORT    ?= 8080

.PHONY: install system-deps browser-deps demo test lint typecheck bench screenshots clean

# open3d needs libusb-1.0 at import time; the browser tests need Debian's chromium.
system-deps:
	@if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    echo "installing libusb-1.0-0 (needed by open3d)"; \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0) >/dev/null; \
	  else \
	    echo "open3d needs libusb-1.0-0: run 'sudo apt-get install libusb-1.0-0', then make again"; exit 1; \
	  fi; \
	fi

browser-deps:
	@if [ ! -x /usr/bin/chromium ]; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    echo "installing Debian's chromium (for the browser tests)"; \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) >/dev/null; \
	  else \
	    echo "the browser tests need chromium: run 'sudo apt-get install chromium', then make again"; exit 1; \
	  fi; \
	fi

$(STAMP): pyproject.toml
	@test -d $(VENV) || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	@echo "compiling the pipeline's numba kernels (once after an install, about 35 s)"
	@$(BIN)/rbcdd detect assets/sim/closed_door.pcd > /dev/null
	@touch $(STAMP)

install: system-deps $(STAMP)

demo: install
	$(BIN)/rbcdd app --host $(HOST) --port $(PORT)

lint: install
	$(BIN)/ruff check rbcdd app tests benchmarks docs
	$(BIN)/ruff format --check rbcdd app tests benchmarks docs

typecheck: install
	$(BIN)/mypy

test: install browser-deps lint typecheck
	$(BIN)/pytest

bench: install browser-deps
	$(BIN)/python -m benchmarks.run
	$(BIN)/python -m benchmarks.app_latency
	$(BIN)/python -m benchmarks.app_load
	$(BIN)/python -m benchmarks.generalize
	$(BIN)/python -m benchmarks.logs

# the debugger's screenshots in docs/images (the README and docs/debugger.md show them)
screenshots: install browser-deps
	$(BIN)/python docs/screenshots.py

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache .hypothesis
