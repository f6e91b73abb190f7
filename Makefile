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
	$(BIN)/ruff check unitraj_awta data_prep tests benchmarks train.py evaluate.py

bench: install
	$(BIN)/python -m benchmarks.run_all

# On a GPU machine: bf16 training step of the paper-size models and the objective on the GPU
# (benchmarks/results/gpu.json), then the report. Refuses to run without a GPU (`--smoke` checks it on CPU).
bench-gpu: install
	$(BIN)/python -m benchmarks.gpu_step
	$(BIN)/python -m benchmarks.performance_report

# The WTA-family study (issue 13 budget): 4,000 training / 600 validation scenes (426 optimizer steps of 32
# per epoch), 30 epochs, seeds 0-2; aWTA with the official schedule (T0 10 m, rho 0.834 per epoch) and the
# paper's rule (awta_auto: T0=auto, cool_by 0.66); resumable (finished runs are skipped, killed ones
# resume), 2 runs at a time, one thread each. CPU cost at the speed of main a3ad1ba (2-core machine, 0.26 s
# per step for Wayformer-tiny, 0.66 s for MTR-tiny, issue 13): ~1.0 CPU-hour a Wayformer-tiny run, ~2.5 an
# MTR-tiny run, ~0.2 an mlp_reference run. `run` (3 models x 6 losses x 3 seeds) ~67 CPU-hours, the grid
# ~24, the L2 ablation ~6, MTR-tiny 64 queries + NMS ~9: ~106 CPU-hours in all (~53 hours of wall time
# on 2 cores); item 3's speed-up divides it. `study-report` rebuilds docs/study from the finished runs.
STUDY := $(BIN)/python -m benchmarks.study_wta
study: install
	$(STUDY) run
	$(STUDY) run --models wayformer_tiny --losses wta awta --set loss.regression=l2 --tag _l2
	$(STUDY) grid --models wayformer_tiny
	$(STUDY) run --models mtr_tiny_nms --losses wta --set loss.assign=anchor --tag _anchor
	$(BIN)/python -m benchmarks.free_hypotheses
	$(STUDY) report

study-report: install
	$(STUDY) report

clean:
	rm -rf $(VENV) outputs multirun
