# CPU machines get the local CPU wheel; GPU users override, e.g.
#   make install TORCH_SPEC="torch==2.13.0 --index-url https://download.pytorch.org/whl/cu128"
TORCH_SPEC ?= torch==2.13.0
WAYMO_SPEC ?= waymo-open-dataset-tf-2-12-0==1.6.7
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export WANDB_MODE ?= offline

.PHONY: help install test test-slow test-all train lint format typecheck bench bench-gpu study study-report clean

help: ## this list
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | sed 's/:.*## /\t/' | expand -t 14

$(STAMP): pyproject.toml Makefile
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q $(TORCH_SPEC)
	$(BIN)/python -c "import torch; print(torch.__version__)" > $(VENV)/.torch_version
	$(BIN)/pip install -q -e ".[av2,womd,dev]"
	$(BIN)/pip install -q --no-deps $(WAYMO_SPEC)
	@# a dependency asking for another torch would have replaced ours: refuse that silently-huge change
	$(BIN)/python -c "import torch,sys; want=open('$(VENV)/.torch_version').read().strip(); \
	  sys.exit(0 if torch.__version__==want else 'torch was replaced: %s -> %s' % (want, torch.__version__))"
	touch $(STAMP)

install: $(STAMP) ## create .venv: torch (TORCH_SPEC), the package with its av2 / womd / dev extras

test: install ## the fast tests (-m "not slow", a few minutes); CI runs test-all
	$(BIN)/python -m pytest -q -n 2 --dist loadfile -m "not slow" tests

test-slow: install ## only the slow end-to-end tests (-m slow)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile -m slow tests

test-all: test test-slow ## every test: the fast set, then the slow end-to-end runs (what CI runs)

train: install ## Wayformer-tiny with aWTA on the synthetic split (created on first use), CPU
	$(BIN)/python train.py

PY_SOURCES := unitraj_awta data_prep studies tests benchmarks train.py evaluate.py
lint: install ## ruff check
	$(BIN)/ruff check $(PY_SOURCES)

format: install ## ruff: sort imports and apply the safe fixes
	$(BIN)/ruff check --fix $(PY_SOURCES)

typecheck: install ## mypy on the library (settings in pyproject.toml)
	$(BIN)/python -m mypy

bench: install ## every benchmark, then docs/performance.md
	$(BIN)/python -m benchmarks.run_all

# On a GPU machine: bf16 training step of the paper-size models and the objective on the GPU
# (benchmarks/results/gpu.json), then the report. Refuses to run without a GPU (`--smoke` checks it on CPU).
bench-gpu: install ## on a GPU machine: bf16 step of the paper-size models and the objective, then the report
	$(BIN)/python -m benchmarks.gpu_step
	$(BIN)/python -m benchmarks.performance_report

# The WTA-family study (issue 13 budget; run list and CPU cost: studies/plan.py, studies/wta.py):
# 102 runs, 70.6 CPU-hours measured on 2-core AMD EPYC VMs (~36 hours wall, 2 runs at a time), resumable. `study-report`
# rebuilds docs/study from the finished runs' committed eval.npz (per-sample validation results written when a
# run ends), so it runs on any clone.
study: install ## the WTA-family study, every run of studies/plan.py (resumable), then its report
	$(BIN)/python -m studies.plan

study-report: install ## rebuild docs/study and BENCHMARKS.md's study tables from the finished runs
	$(BIN)/python -m studies.wta report

clean: ## remove .venv, outputs, multirun
	rm -rf $(VENV) outputs multirun
