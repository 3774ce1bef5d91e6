# aligner: developer targets. The README's two commands are what a fresh machine runs.
#
# The interpreter: $(PYTHON) if given (make PYTHON=...), else the project's venv
# .venv/bin/python, which the first target that needs it creates from the project's own
# files (python3 -m venv .venv && pip install -e '.[test]': about a minute, once; again
# when pyproject.toml or setup.py change). Nothing needs an activated venv.
VENV_PYTHON := $(CURDIR)/.venv/bin/python
VENV_STAMP := $(CURDIR)/.venv/.installed
ifeq ($(origin PYTHON),undefined)
  PYTHON := $(VENV_PYTHON)
  SETUP := $(VENV_STAMP)
endif

.PHONY: python-ok derive check-derive test test-fast bench monte-carlo c docs-numbers

## the project's venv, installed editable with the test extras
$(VENV_STAMP): pyproject.toml setup.py
	python3 -m venv $(CURDIR)/.venv
	$(VENV_PYTHON) -m pip install -q -e '.[test]'
	@touch $@

## fail with a how-to when $(PYTHON) cannot import aligner and its generated code
python-ok: $(SETUP)
	@$(PYTHON) -c "import aligner.generated" 2>/dev/null || { \
	  echo "make: $(PYTHON) cannot import aligner.generated (aligner is not installed for it)." >&2; \
	  echo "  Set up the project's venv once:  python3 -m venv .venv && .venv/bin/pip install -e '.[test]'" >&2; \
	  echo "  or name an interpreter that has it:  make $(or $(MAKECMDGOALS),derive) PYTHON=/path/to/python" >&2; \
	  exit 1; }

## regenerate generated/ (C and Python) from the symbolic derivations in derive/
derive: python-ok
	PYTHONHASHSEED=0 $(PYTHON) -m derive

## fail with a diff if generated/ is not what derive/ makes
check-derive: python-ok
	PYTHONHASHSEED=0 $(PYTHON) -m derive --check

## every test (CI); `make test-fast` skips the long ones
test: python-ok
	$(PYTHON) -m pytest -q

test-fast: python-ok
	$(PYTHON) -m pytest -q -m "not slow"

bench: python-ok
	$(PYTHON) -m benchmarks.run

## re-make every cheap published table (README.md, docs/), each spliced between its markers
## (benchmarks/docs_published_numbers.py; the expensive ones: docs/published-numbers.md)
docs-numbers: python-ok
	$(PYTHON) -m benchmarks.docs_published_numbers

## build the embeddable C runtime (c/): static + shared library, aligner_stream, bench_runtime
c:
	$(MAKE) -C c

## the Monte Carlo campaign of benchmarks/README.md (every case, 100 seeds; long on 2 cores)
monte-carlo: python-ok
	$(PYTHON) -m benchmarks.mc_campaign --seeds 100 --write
