# The two commands of the README: `make demo` and `make test`.
VENV   ?= .venv
PY     := $(VENV)/bin/python
PIP    := $(VENV)/bin/pip
STAMP  := $(VENV)/.installed
TSTAMP := $(VENV)/.installed-test

.PHONY: demo test lint bench clean

$(PY):
	python3 -m venv $(VENV)

# torch first, pinned, so that no CUDA build is pulled in.
$(STAMP): pyproject.toml | $(PY)
	$(PIP) install torch==2.13.0
	$(PIP) install -e .
	touch $@

$(TSTAMP): $(STAMP) pyproject.toml
	$(PIP) install -e '.[test]'
	touch $@

# the installed entry point `ratnn` (pyproject's [project.scripts]); a few minutes on 2 cores
demo: $(STAMP)
	$(VENV)/bin/ratnn reproduce --quick --out out

test: $(TSTAMP)
	$(VENV)/bin/ruff check .
	OMP_NUM_THREADS=1 $(PY) -m pytest -q -n auto --dist worksteal --durations=15

bench: $(TSTAMP)
	$(PY) bench/activations.py
	$(PY) bench/sos.py

clean:
	rm -rf $(VENV) out build *.egg-info
