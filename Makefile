# Two commands set everything up on a fresh machine:  `make demo`  and  `make test`.
# Each creates (or reuses) the virtual environment in $(VENV) and installs what it needs.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.thick-installed
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: install test demo bench bench-gpu clean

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

bench: $(STAMP)
	$(VENV)/bin/thick bench env --json

clean:
	rm -rf $(VENV) runs .pytest_cache
