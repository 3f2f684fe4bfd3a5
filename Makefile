# flexlink — one-command set-up, tests, default experiment and benchmarks.
#
#   make setup   create .venv (CPython 3.11), install pinned deps, build flexlink_msgs,
#                install the core (editable) and the ament_python node packages
#   make test    setup, then ruff + pytest
#   make run     setup, then the default experiment through the node graph, and the batch comparison
#   make bench   setup + bench deps, then tests/benchmarks/run.py (one JSON line per figure) -> docs/benchmarks.md
#   make faults  setup, then the fault campaign (tests/faults/campaign.py) -> docs/reliability.md
#   make soak    setup, then the 30-minute realtime soak -> docs/reliability.md's soak section
#   make observer  setup, then the default set on a 4096-count encoder (batch, 1 minute) -> docs/observer.md
#   make lock    regenerate requirements/lock.txt after editing requirements/*.txt
#   make clean   remove .venv and build/
#
# Every step leaves a stamp in .venv/.stamps/ whose name carries a hash of the step's inputs, so a
# step reruns only when its inputs change (not when files are merely touched) and a second
# `make setup` does nothing.

SHELL := /bin/bash
.DEFAULT_GOAL := help

VENV      := .venv
PY        := $(VENV)/bin/python
STAMPS    := $(VENV)/.stamps
# CPython 3.11 on PATH, else pyenv's shim
PYTHON311 ?= $(shell command -v python3.11 2>/dev/null || echo /root/.pyenv/shims/python3.11)

# The ROS wheels find packages, type supports and the rmw library through the ament index of the
# venv. Their .pth re-executes Python once with LD_LIBRARY_PATH set, guarded by
# _ROS_WHEELS_BOOTSTRAP_COMPLETE; never inherit that guard from the caller.
export AMENT_PREFIX_PATH := $(CURDIR)/$(VENV)
export PIP_DISABLE_PIP_VERSION_CHECK := 1
unexport _ROS_WHEELS_BOOTSTRAP_COMPLETE

NODE_PKGS := flexlink_sim flexlink_control flexlink_hw
LINT_DIRS := src tests tools flexlink_msgs $(NODE_PKGS)

# hash_files FILES...: short content hash of the listed files (names included, order fixed)
hash_files = $(shell { printf '%s\n' $(sort $(1)); cat $(sort $(1)); } 2>/dev/null | sha256sum | cut -c1-16)
# tree_files DIR: the files of a package directory, without caches and build products
tree_files = $(shell find $(1) -type f ! -path '*/__pycache__/*' ! -name '*.pyc' ! -path '*.egg-info/*')

DEPS_HASH  := $(call hash_files,requirements/runtime.txt requirements/build.txt requirements/dev.txt \
                requirements/lock.txt tools/install_deps.sh tools/patch_cmake_exports.py)
MSGS_HASH  := $(call hash_files,$(call tree_files,flexlink_msgs) tools/build_msgs.sh)-$(DEPS_HASH)
CORE_HASH  := $(call hash_files,pyproject.toml)-$(DEPS_HASH)
BENCH_HASH := $(call hash_files,requirements/bench.txt requirements/lock.txt)

DEPS_STAMP  := $(STAMPS)/deps-$(DEPS_HASH)
MSGS_STAMP  := $(STAMPS)/msgs-$(MSGS_HASH)
CORE_STAMP  := $(STAMPS)/core-$(CORE_HASH)
BENCH_STAMP := $(STAMPS)/bench-$(BENCH_HASH)
# one stamp per node package: $(STAMPS)/pkg-<pkg>-<hash>
pkg_stamp   = $(STAMPS)/pkg-$(1)-$(call hash_files,$(call tree_files,$(1)) tools/install_ament_python.sh)-$(DEPS_HASH)
PKG_STAMPS  := $(foreach p,$(NODE_PKGS),$(call pkg_stamp,$(p)))

.PHONY: help setup test lint run bench faults soak observer lock clean

help:
	@sed -n '3,11s/^# \{0,1\}//p' $(firstword $(MAKEFILE_LIST))

## ---- set-up -----------------------------------------------------------------------------------
setup: $(DEPS_STAMP) $(MSGS_STAMP) $(CORE_STAMP) $(PKG_STAMPS)
	@echo "==> set-up complete: $(VENV) (python $$($(PY) -c 'import platform; print(platform.python_version())'))"

# the interpreter: CPython 3.11 is required (the ROS wheels are cp311)
$(PY):
	@echo "==> creating $(VENV) with $(PYTHON311)"
	@$(PYTHON311) -c 'import sys; assert sys.version_info[:2] == (3, 11), sys.version'
	$(PYTHON311) -m venv $(VENV)

# pinned dependencies (+ AMENT_PREFIX_PATH .pth, + patched CMake exports of the ROS wheels)
$(DEPS_STAMP): | $(PY)
	bash tools/install_deps.sh $(VENV)
	@mkdir -p $(STAMPS) && rm -f $(STAMPS)/deps-* && touch $@

# the interface package, built with CMake against the wheels
$(MSGS_STAMP): $(DEPS_STAMP)
	bash tools/build_msgs.sh $(VENV)
	@rm -f $(STAMPS)/msgs-* && touch $@

# the core library, editable: edits under src/ take effect without reinstalling
$(CORE_STAMP): $(DEPS_STAMP)
	@echo "==> installing flexlink (editable, log: build/logs/core.log)"
	@mkdir -p build/logs
	@$(PY) -m pip install --no-deps --no-build-isolation -e . > build/logs/core.log 2>&1 \
	    || { grep -v "^WARNING: Location 'file://" build/logs/core.log | tail -n 40; exit 1; }
	@rm -f $(STAMPS)/core-* && touch $@

# the ament_python node packages, installed colcon-style (rerun when any of their files change)
define NODE_PKG_RULE
$(call pkg_stamp,$(1)): $(DEPS_STAMP)
	bash tools/install_ament_python.sh $(VENV) $(1)
	@rm -f $(STAMPS)/pkg-$(1)-* && touch $$@
endef
$(foreach p,$(NODE_PKGS),$(eval $(call NODE_PKG_RULE,$(p))))

# benchmark-only dependencies
$(BENCH_STAMP): $(DEPS_STAMP)
	@echo "==> installing benchmark dependencies (log: build/logs/pip-bench.log)"
	@$(PY) -m pip install -r requirements/bench.txt -c requirements/lock.txt > build/logs/pip-bench.log 2>&1 \
	    || { grep -v "^WARNING: Location 'file://" build/logs/pip-bench.log | tail -n 40; exit 1; }
	@rm -f $(STAMPS)/bench-* && touch $@

## ---- use ----------------------------------------------------------------------------------------
# ruff first (fast), then the whole test suite
test: setup
	$(VENV)/bin/ruff check $(LINT_DIRS)
	$(PY) -m pytest

lint: setup
	$(VENV)/bin/ruff check $(LINT_DIRS)

# the default experiment through the node graph (lockstep), recorded to bags/<date-time>_robust_adrc/ with
# its report written inside the bag directory, then the batch comparison of all laws with the paper's Table V
run: setup
	@bag=bags/$$(date +%Y%m%d-%H%M%S)_robust_adrc; \
	$(VENV)/bin/flexlink launch sim_robust_adrc --mode lockstep --duration 10 --record $$bag && \
	$(VENV)/bin/flexlink analyze $$bag --report $$bag/report && \
	echo "report: $$bag/report/report.md"
	$(VENV)/bin/flexlink simulate --compare

bench: setup $(BENCH_STAMP)
	$(PY) tests/benchmarks/run.py --write docs/benchmarks.md

# every fault case against the real graphs (about 15 minutes here); writes the results table
faults: setup
	$(PY) tests/faults/campaign.py --write docs/reliability.md

# the shipped sim graph 30 minutes in real time, recorded: loss, memory, deadlines per 5 minutes
soak: setup
	$(PY) tests/benchmarks/run.py soak --write docs/reliability.md

# the default set on the SRV02's 4096-count encoder against exact measurement: issue 19's goals
observer: setup
	$(PY) tools/observer_goals.py --write docs/observer.md

## ---- maintenance ------------------------------------------------------------------------------
# resolves requirements/*.txt from scratch (needs only the venv's pip, not the old lock)
lock: | $(PY)
	$(PY) tools/lock_requirements.py

clean:
	rm -rf $(VENV) build
