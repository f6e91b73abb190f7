# CPU machines get the local CPU wheel; GPU users override, e.g.
#   make install TORCH_SPEC="torch==2.13.0 --index-url https://download.pytorch.org/whl/cu128"
TORCH_SPEC ?= torch==2.13.0
WAYMO_SPEC ?= waymo-open-dataset-tf-2-12-0==1.6.7
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export WANDB_MODE ?= offline

.PHONY: install test train lint bench study study-report clean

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

# The WTA-family study (issue 7): ~3-11 CPU-minutes a run, 2 at a time; resumable (finished runs are
# skipped, killed ones resume). `study-report` rebuilds docs/study from the finished runs.
STUDY := $(BIN)/python -m benchmarks.study_wta
study: install
	$(STUDY) run
	$(STUDY) run --models wayformer_tiny --losses wta awta --set loss.regression=l2 --tag _l2
	$(STUDY) grid --models wayformer_tiny
	$(STUDY) grid --models wayformer_tiny --seeds 0 --linear
	$(STUDY) grid --models wayformer_tiny --seeds 0 1 --T0s 2 --rhos 0.6
	$(STUDY) run --models mtr_tiny_nms --losses wta --seeds 0 --set loss.assign=anchor --tag _anchor
	$(STUDY) run --models mtr_tiny --losses wta --seeds 0 --set model.mlp_norm=layer model.polyline_norm=layer --tag _ln
	$(STUDY) run --models mtr_tiny --set model.query_init=random --tag _randq
	$(STUDY) run --models wayformer_tiny --losses wta --seeds 0 --epochs 30 --tag _e30
	$(STUDY) run --models wayformer_tiny --losses awta --seeds 0 --epochs 30 --T0 10 --rho 0.834 --tag _e30_T10_rho0.834
	$(STUDY) report

study-report: install
	$(STUDY) report

clean:
	rm -rf $(VENV) outputs multirun
