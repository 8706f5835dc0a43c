# bowsim: the two commands are `make demo` and `make test`. Each bootstraps what it needs
# (tools/bootstrap.sh) and skips setup steps whose inputs have not changed (stamps).
SHELL := /bin/bash
.DEFAULT_GOAL := help

STAMP_DEPS  := .venv/.bowsim-deps
STAMP_BUILD := ros_ws/install/.bowsim-build
WS_SOURCES  := $(shell find ros_ws/src/bowsim_msgs bowsim_nodes -type f ! -path '*/__pycache__/*' ! -name '*.pyc' 2>/dev/null)
IN_ENV      := . tools/env.sh &&
STK_DRIVER  := benchmarks/stk_bowed/build/bowed_driver

.PHONY: help setup test lint demo bench stk-peer clean

help:
	@echo "make demo   - run the end-to-end demo (sets everything up first)"
	@echo "make test   - run the test suite (sets everything up first)"
	@echo "make bench  - run the benchmarks, write benchmarks/results.json"
	@echo "make setup  - only the setup: .venv with pinned wheels + colcon build of ros_ws"
	@echo "make clean  - remove build products (keeps .venv)"

setup: $(STAMP_BUILD)

$(STAMP_DEPS): requirements.txt constraints.txt pyproject.toml tools/bootstrap.sh
	tools/bootstrap.sh deps
	touch $@

$(STAMP_BUILD): $(STAMP_DEPS) $(WS_SOURCES)
	tools/bootstrap.sh build
	touch $@

lint: setup
	$(IN_ENV) ruff check .

test: lint
	$(IN_ENV) python -m pytest

demo: setup
	$(IN_ENV) python tools/demo.py

bench: setup stk-peer
	$(IN_ENV) python benchmarks/run.py

# the STK Bowed peer of bench_peer.py; without libstk-dev the stk_* keys are left out
stk-peer:
	@if [ -f /usr/include/stk/Bowed.h ]; then $(MAKE) --no-print-directory $(STK_DRIVER); \
	else echo "make stk-peer: libstk-dev is missing (sudo apt-get install libstk-dev);" \
	  "bench_peer.py leaves the stk_* keys out"; fi

$(STK_DRIVER): benchmarks/stk_bowed/driver.cpp
	mkdir -p $(@D)
	g++ -O2 -std=c++17 -Wall -o $@ $< -lstk

clean:
	rm -rf ros_ws/build ros_ws/install ros_ws/log benchmarks/stk_bowed/build
