# edgedeform — set up, run, test.  Every target that runs code depends on `setup`, which is
# idempotent and fast when nothing changed (apt skipped when all packages are present, pip skipped
# while .venv/.stamp is newer than pyproject.toml).

SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := help

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.stamp
PYTEST_ARGS ?=

# Compiled numba code is cached inside the repo so that repeated runs skip JIT compilation.
export NUMBA_CACHE_DIR := $(CURDIR)/.cache/numba

# Debian 12 packages: X server for GUI tests, GL/EGL for VTK with Mesa's software rasteriser
# (llvmpipe, which the image baselines were made with), libusb for open3d, the Qt xcb plugin's
# libraries, the OpenMP runtime, python3-venv so `python3 -m venv` works on a bare machine, and
# headless Chromium with the DejaVu fonts for the tests that read `check --report` pages;
# x11-utils (xwininfo: the GUI signal tests find the editor's window with it).
APT_PACKAGES := xvfb xauth libgl1 libegl1 libgl1-mesa-dri libglx-mesa0 libegl-mesa0 \
	libusb-1.0-0 libxkbcommon-x11-0 libxcb-cursor0 libxcb-icccm4 libxcb-keysyms1 \
	libxcb-shape0 libxcb-xinerama0 libxcb-randr0 libxcb-render-util0 libxcb-image0 \
	libxrender1 libxi6 libdbus-1-3 libfontconfig1 libglib2.0-0 libgomp1 python3 python3-venv \
	chromium fonts-dejavu-core x11-utils

.PHONY: help setup system-deps demo test lint bench clean distclean fuzz peer-corpora

help:
	@echo "make demo       set up, then deform a sample mesh headless (writes a mesh and a PNG)"
	@echo "make test       set up, then run all tests (GUI tests under Xvfb via pytest-xvfb)"
	@echo "make setup      install Debian packages (as root) and the .venv"
	@echo "make lint       ruff check core app tests __init__.py"
	@echo "make bench      run the benchmark"
	@echo "make fuzz       fuzz intake and sessions for FUZZ_SECONDS (600); findings in fuzz-out/"
	@echo "make peer-corpora TRIMESH_GIT=PATH  remake tests/peer_corpora/ from a trimesh git directory"
	@echo "make clean      remove caches and outputs; make distclean also removes .venv"

setup: system-deps $(STAMP)

system-deps:
	@missing=""; \
	for p in $(APT_PACKAGES); do \
		dpkg-query -W -f='$${db:Status-Abbrev}' "$$p" 2>/dev/null | grep -q '^ii' || missing="$$missing $$p"; \
	done; \
	if [ -z "$$missing" ]; then \
		exit 0; \
	elif ! command -v apt-get >/dev/null 2>&1; then \
		echo "setup: no apt-get here; make sure these are installed:$$missing" >&2; \
	elif [ "$$(id -u)" != 0 ]; then \
		echo "setup: not root, skipping apt-get; missing packages:$$missing" >&2; \
	else \
		echo "setup: apt-get install$$missing"; \
		export DEBIAN_FRONTEND=noninteractive; \
		apt-get update -q; \
		apt-get install -y -q --no-install-recommends $$missing; \
	fi

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' || \
		{ echo "setup: $(PYTHON) is older than 3.11" >&2; exit 1; }
	@[ -x $(BIN)/python ] || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[all,dev]'
	@touch $(STAMP)

demo: setup
	$(BIN)/edgedeform demo

test: setup
	@mkdir -p $(NUMBA_CACHE_DIR)
	$(BIN)/python -m pytest -q $(PYTEST_ARGS)

lint: setup
	$(BIN)/ruff check core app tests __init__.py

bench: setup
	$(BIN)/edgedeform bench

clean:
	rm -rf .cache out build dist .pytest_cache .ruff_cache .hypothesis *.egg-info
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)

# Fuzz the intake and sessions (tools/fuzz.py; findings and summary.json in fuzz-out/).
FUZZ_SECONDS ?= 600
FUZZ_INPUTS ?= 0
fuzz: setup
	nice -n 19 $(BIN)/python tools/fuzz.py --seconds $(FUZZ_SECONDS) --inputs $(FUZZ_INPUTS) --out fuzz-out

# Remake the peer corpus shipped in tests/peer_corpora/ from a git directory of trimesh (the
# tests use the shipped archive; this is only for a newer trimesh).
peer-corpora:
	@[ -n "$(TRIMESH_GIT)" ] || { echo "peer-corpora: give TRIMESH_GIT=PATH/TO/trimesh/.git" >&2; exit 2; }
	$(PYTHON) tools/peer_corpora.py --git-dir "$(TRIMESH_GIT)"
