# CPU machines get the local CPU wheel; GPU users override, e.g.
#   make install TORCH_SPEC="torch==2.13.0 --index-url https://download.pytorch.org/whl/cu128"
TORCH_SPEC ?= torch==2.13.0
WAYMO_SPEC ?= waymo-open-dataset-tf-2-12-0==1.6.7
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export WANDB_MODE ?= offline

.PHONY: install test train lint bench bench-gpu study study-report clean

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

install: $(STAMP)

test: install
	$(BIN)/python -m pytest -q -n 2 --dist loadfile tests

train: install
	$(BIN)/python train.py

lint: install
	$(BIN)/ruff check unitraj_awta data_prep studies tests benchmarks train.py evaluate.py

bench: install
	$(BIN)/python -m benchmarks.run_all

# On a GPU machine: bf16 training step of the paper-size models and the objective on the GPU
# (benchmarks/results/gpu.json), then the report. Refuses to run without a GPU (`--smoke` checks it on CPU).
bench-gpu: install
	$(BIN)/python -m benchmarks.gpu_step
	$(BIN)/python -m benchmarks.performance_report

# The WTA-family study (issue 13 budget; run list and CPU cost: studies/plan.py, studies/wta.py):
# ~106 CPU-hours in all on a 2-core machine, resumable. `study-report` rebuilds docs/study from the
# finished runs that have a local checkpoint.
study: install ## the WTA-family study, every run of studies/plan.py (resumable), then its report
	$(BIN)/python -m studies.plan

study-report: install ## rebuild docs/study and BENCHMARKS.md's study tables from the finished runs
	$(BIN)/python -m studies.wta report

clean:
	rm -rf $(VENV) outputs multirun
