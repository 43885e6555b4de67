# quat_tools: the entry points for a newcomer. Everything installs into .venv by itself.
#   make test   install (once) and run the whole test suite
#   make demo   install (once) and run the main job on built-in data
#   make bench  install (once) and run the benchmarks, printing ratios to the baselines

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

# DDS discovery stays on this machine, and runs of the suite keep to their own domain.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 73
export PYTHONDONTWRITEBYTECODE := 1

.PHONY: all install test demo bench lint clean

all: test

$(PY):
	$(PYTHON) -m venv $(VENV)

$(STAMP): setup.py setup.cfg package.xml | $(PY)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[ros,test,bags]'
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest test

lint: $(STAMP)
	$(PY) -m pytest -m linter test

demo: $(STAMP)
	$(PY) -m quat_tools.demo

bench: $(STAMP)
	$(PY) bench/bench_core.py
	ROS_DOMAIN_ID=74 $(PY) bench/bench_node.py
	$(PY) bench/bench_bags.py

clean:
	rm -rf $(VENV) build install log *.egg-info .pytest_cache .hypothesis
