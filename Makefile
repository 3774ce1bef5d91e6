# aligner: developer targets. The README's two commands are what a fresh machine runs.
PYTHON ?= python3

.PHONY: derive check-derive test bench monte-carlo c

## regenerate generated/ (C and Python) from the symbolic derivations in derive/
derive:
	PYTHONHASHSEED=0 $(PYTHON) -m derive

## fail with a diff if generated/ is not what derive/ makes
check-derive:
	PYTHONHASHSEED=0 $(PYTHON) -m derive --check

test:
	$(PYTHON) -m pytest -q

bench:
	$(PYTHON) benchmarks/run.py

## build the embeddable C runtime (c/): static + shared library, aligner_stream, bench_runtime
c:
	$(MAKE) -C c

## the Monte Carlo campaign of benchmarks/README.md (every case, 100 seeds; long on 2 cores)
monte-carlo:
	$(PYTHON) benchmarks/monte_carlo.py --seeds 100 --write-readme
