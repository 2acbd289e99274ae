# fogsim developer entry points. Needs only python3 (>= 3.10) and make.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
OUT    ?= demo_out
# PyTorch and torchvision for the optional torch extras, installed by `make test` before the other
# extras. On this project's machines torch==2.14.1 + torchvision==0.29.1 lie on local disk (a CUDA
# build of torch, run on the CPU; the CPU-only torch 2.13.0 on disk has no torchvision that imports
# beside it). Elsewhere, pick a CPU build, e.g.
#   make test TORCH_SPEC="torch torchvision --index-url https://download.pytorch.org/whl/cpu"
# or skip torch with TORCH_SPEC= (its tests are then skipped).
TORCH_SPEC ?= torch==2.14.1 torchvision==0.29.1
# mmengine (the mmdet3d integration's registry) without its opencv-python requirement: that GUI
# build would overwrite opencv-python-headless's cv2 files and needs libGL.
MMENGINE_SPEC ?= mmengine>=0.10
MMENGINE_DEPS ?= addict rich termcolor yapf pyyaml
CORE_STAMP := $(VENV)/.fogsim-core
DEV_STAMP  := $(VENV)/.fogsim-dev

.PHONY: demo test bench install install-dev clean help

help:
	@echo "make demo   - create $(VENV), install fogsim (core only), run 'fogsim demo' into $(OUT)/"
	@echo "make test   - install the test tools and every optional extra, run the whole test suite"
	@echo "make bench  - run the benchmarks in bench/ (median-of-several tables)"

$(CORE_STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e .
	@touch $(CORE_STAMP)

$(DEV_STAMP): $(CORE_STAMP)
	$(if $(strip $(TORCH_SPEC)),$(PY) -m pip install --quiet $(TORCH_SPEC))
	$(PY) -m pip install --quiet -e ".[dev]"
	$(if $(strip $(MMENGINE_SPEC)),$(PY) -m pip install --quiet --no-deps "$(MMENGINE_SPEC)" && $(PY) -m pip install --quiet $(MMENGINE_DEPS))
	@# Chromium for the browser tests of fogsim view (tests/view; skipped without it), as root via apt
	@if [ ! -x /usr/bin/chromium ] && command -v apt-get >/dev/null 2>&1 && [ "$$(id -u)" = 0 ]; then \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) >/dev/null \
	  || echo "note: could not install chromium; the browser tests in tests/view will be skipped"; fi
	@touch $(DEV_STAMP)

install: $(CORE_STAMP)
install-dev: $(DEV_STAMP)

demo: $(CORE_STAMP)
	$(VENV)/bin/fogsim demo --out $(OUT)

test: $(DEV_STAMP)
	$(PY) -m pytest -q -n 2

bench: $(DEV_STAMP)
	@for b in bench/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache
