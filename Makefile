# The two commands of the README: `make demo` and `make test`.
VENV   ?= .venv
PY     := $(VENV)/bin/python
PIP    := $(VENV)/bin/pip
STAMP  := $(VENV)/.installed
TSTAMP := $(VENV)/.installed-test

.PHONY: demo test lint bench clean

$(PY):
	python3 -m venv $(VENV)

# torch first, pinned, so that pip does not pull in a CUDA build of torch.
$(STAMP): pyproject.toml | $(PY)
	$(PIP) install torch==2.13.0
	$(PIP) install -e .
	touch $@

$(TSTAMP): $(STAMP) pyproject.toml
	$(PIP) install -e '.[test]'
	touch $@

demo: $(STAMP)
	$(PY) -m examples.demo --out out

test: $(TSTAMP)
	$(VENV)/bin/ruff check .
	$(PY) -m pytest -q

bench: $(TSTAMP)
	$(PY) bench/activations.py
	$(PY) bench/sos.py

clean:
	rm -rf $(VENV) out build *.egg-info
