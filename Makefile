# Two entry points for a fresh Debian / Python 3.11 machine:
#   make run    set up .venv and run the main job (three-node pipeline, default scenario)
#   make offline  the same identification offline, no ROS (identify_offline)
#   make test   set up .venv and run the whole test suite
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# Isolate ROS traffic to loopback; the tests pick their own ROS_DOMAIN_ID.
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export PYTHONPATH := $(CURDIR)$(if $(PYTHONPATH),:$(PYTHONPATH))

.PHONY: setup run offline test lint bench clean

setup: $(STAMP)

$(STAMP): requirements.txt requirements-dev.txt
	$(PYTHON) -m venv $(VENV)
	touch $(VENV)/COLCON_IGNORE
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements-dev.txt
	touch $(STAMP)

run: $(STAMP)
	$(PY) -m lpv_ident.ros.runner

offline: $(STAMP)
	$(PY) -m lpv_ident.evaluation.offline

test: $(STAMP)
	$(PY) -m pytest

lint: $(STAMP)
	$(PY) -m pytest -m lint

bench: $(STAMP)
	for script in bench/bench_*.py; do $(PY) $$script || exit 1; done

clean:
	rm -rf $(VENV) build install log .pytest_cache
