# fogsim developer entry points. Needs only python3 (>= 3.10) and make.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.fogsim-installed
OUT    ?= demo_out
# PyTorch for the optional torch extra. On this project's machines torch==2.13.0 is a CPU build on
# local disk (fast); elsewhere set TORCH_SPEC="torch --index-url https://download.pytorch.org/whl/cpu"
# or TORCH_SPEC= (empty) to skip torch (its tests are then skipped).
TORCH_SPEC ?= torch==2.13.0
EXTRAS ?= dev

.PHONY: demo test bench install clean help

help:
	@echo "make demo   - create $(VENV), install fogsim, run 'fogsim demo' into $(OUT)/"
	@echo "make test   - run the whole test suite in the same environment"
	@echo "make bench  - run the benchmarks in bench/ (prints median-of-several tables)"

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(if $(strip $(TORCH_SPEC)),$(PY) -m pip install --quiet $(TORCH_SPEC))
	$(PY) -m pip install --quiet -e ".[$(EXTRAS)]"
	@touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/fogsim demo --out $(OUT)

test: $(STAMP)
	$(PY) -m pytest -q -n 2

bench: $(STAMP)
	@for b in bench/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache
