# Two commands for a new user: `make demo` and `make test`. Both create .venv if absent.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.icwm-installed

export MUJOCO_GL ?= egl
export OMP_NUM_THREADS ?= 1

.PHONY: demo test bench install

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# torch first: the local CPU wheel; a bare `torch` would pull a multi-GB CUDA build.
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[dev,ray]'
	touch $(STAMP)

demo: $(STAMP)
	# the smoke profile of the main command on one env; prints where report.md is
	$(PY) -m experiments.run --env give_way --profile smoke --out runs --workers 2

test: $(STAMP)
	$(PY) -m ruff check .
	$(VENV)/bin/lint-imports
	$(PY) -m pytest -q

bench: $(STAMP)
	@for b in benchmarks/*.py; do echo "== $$b"; $(PY) $$b --quick || exit 1; done
