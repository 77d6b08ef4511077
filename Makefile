# Two commands set everything up on a fresh machine:  `make demo`  and  `make test`.
# Each creates (or reuses) the virtual environment in $(VENV) and installs what it needs.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.thick-installed
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: install test demo bench bench-gpu bench-sheeprl clean

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# the CPU build of torch first, so that no CUDA build is pulled in
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[all,test]"
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q -m "not slow" tests

demo: $(STAMP)
	$(VENV)/bin/thick demo --out runs/demo

bench-gpu: $(STAMP)
	$(PY) -m thick_agents.benchmarks.gpu_check

# SheepRL 0.8.4 lives in its own virtual environment; the anchor times both DreamerV2 updates
# in alternating processes (thick_agents/benchmarks/sheeprl_anchor.py)
SHEEPRL_VENV ?= .venv-sheeprl
SHEEPRL_STAMP := $(SHEEPRL_VENV)/.sheeprl-installed

$(SHEEPRL_STAMP):
	test -x $(SHEEPRL_VENV)/bin/python || python3 -m venv $(SHEEPRL_VENV)
	$(SHEEPRL_VENV)/bin/python -m pip install -q torch==2.13.0
	$(SHEEPRL_VENV)/bin/python -m pip install -q sheeprl==0.8.4
	touch $(SHEEPRL_STAMP)

bench-sheeprl: $(STAMP) $(SHEEPRL_STAMP)
	$(PY) -m thick_agents.benchmarks.sheeprl_anchor --sheeprl-python $(SHEEPRL_VENV)/bin/python --json

bench: $(STAMP)
	$(VENV)/bin/thick bench env --json

clean:
	rm -rf $(VENV) $(SHEEPRL_VENV) runs .pytest_cache
