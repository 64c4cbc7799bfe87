# The two commands of the README: `make demo` and `make test`; `make fuzz` and
# `make soundness` before a release.
VENV   ?= .venv
PY     := $(VENV)/bin/python
PIP    := $(VENV)/bin/pip
STAMP  := $(VENV)/.installed
TSTAMP := $(VENV)/.installed-test

.PHONY: demo test fuzz soundness lint bench clean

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
	OMP_NUM_THREADS=1 $(PY) -m pytest -q -n auto --dist worksteal --durations=15 -m "not exhaustive"

# The generated loops of tests/soundness beyond make test's fixed subset (pytest's
# `exhaustive` marker: 520 loops, about 30 CPU-minutes; a fifth part of the property
# tests' loops) and the published loops' plain calls (Yang et al.'s pendulum and PVTOL, the
# NLC cart-pole: about 18 CPU-minutes), each claim judged by simulation.
soundness: $(TSTAMP)
	OMP_NUM_THREADS=1 $(PY) -m pytest -q -n auto --dist worksteal -m exhaustive

# The property tests (pytest's `hypothesis` marker) with fresh random draws from SEED and
# FUZZ_FACTOR times their examples (tests/conftest.py); `make test` draws fixed ones.
# A failure is reproduced by `make fuzz SEED=<the seed printed>`; keep it as an @example.
ifndef SEED
SEED := $(shell od -An -N4 -tu4 /dev/urandom | tr -d ' ')
endif
FUZZ_FACTOR ?= 5

fuzz: $(TSTAMP)
	@echo "make fuzz: hypothesis seed $(SEED), $(FUZZ_FACTOR)x examples (rerun: make fuzz SEED=$(SEED))"
	OMP_NUM_THREADS=1 FUZZ_FACTOR=$(FUZZ_FACTOR) $(PY) -m pytest -q -n auto --dist worksteal \
		-m hypothesis --hypothesis-profile=fuzz --hypothesis-seed=$(SEED)
	@echo "make fuzz: passed with hypothesis seed $(SEED)"

bench: $(TSTAMP)
	$(PY) bench/activations.py
	$(PY) bench/sos.py

clean:
	rm -rf $(VENV) out build *.egg-info
