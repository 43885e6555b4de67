# quat_tools: the entry points for a newcomer. Everything installs into .venv by itself.
#   make test   install (once) and run the whole test suite (ROS-free part, then ROS part)
#   make demo   install (once) and run the main job on built-in data
#   make bench  install (once) and run the benchmarks, printing ratios to the baselines
#   make soak   install (once) and run attitude_node under mixed load for 60 s, checked

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

# DDS discovery stays on this machine, and runs of the suite keep to their own domain.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 73
export PYTHONDONTWRITEBYTECODE := 1

.PHONY: all install test demo bench soak lint clean

all: test

$(PY):
	$(PYTHON) -m venv $(VENV)

$(STAMP): setup.py setup.cfg package.xml tools/build_tf2_msgs.py quat_tools/core/_ckernels.c | $(PY)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[ros,test,bags,fusion,cluster]'
	$(PY) tools/build_tf2_msgs.py
	touch $(STAMP)

install: $(STAMP)

# The ROS-free part first, on an interpreter where rclpy and the ROS message packages are
# made unimportable (test/no_ros.py): the core and the bag tools must need none of them.
# Then the ROS part: real nodes over real DDS.
test: $(STAMP)
	PYTHONPATH=test $(PY) -m pytest -p no_ros -m "not ros" test
	$(PY) -m pytest -m ros test

lint: $(STAMP)
	$(PY) -m pytest -m linter test

demo: $(STAMP)
	$(PY) -m quat_tools.demo

# the peer libraries of bench_peers.py, for the benchmarks only
$(VENV)/.bench-stamp: $(STAMP)
	$(PY) -m pip install --quiet -e '.[bench]'
	touch $@

bench: $(STAMP) $(VENV)/.bench-stamp
	$(PY) bench/bench_core.py
	$(PY) bench/bench_peers.py
	ROS_DOMAIN_ID=74 $(PY) bench/bench_node.py
	$(PY) bench/bench_bags.py
	$(PY) bench/bench_storage.py
	ROS_DOMAIN_ID=77 $(PY) bench/bench_fusion.py

soak: $(STAMP)
	ROS_DOMAIN_ID=75 $(PY) bench/soak.py --seconds 60

clean:
	rm -rf $(VENV) build install log *.egg-info .pytest_cache .hypothesis
