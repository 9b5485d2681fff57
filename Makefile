# Every target installs what it needs first: `make demo` and `make test` work on a fresh clone.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
DEMO    ?= data/demo

.PHONY: setup demo test test-fast lint typecheck docs bench ablation loss-weights clean

setup: $(STAMP)

# After the packages, DeepSpeed's communication op for the CPU is built into ~/.cache/torch_extensions: DeepSpeed
# otherwise compiles it (g++) in its first run on this machine, or from another folder's venv.

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet torch==2.14.1 torchvision==0.29.1
	$(BIN)/pip install --quiet -e ".[synth,deepspeed,dev]"
	$(BIN)/python -c "from deepspeed.comm.torch import build_shm_op; build_shm_op()" || \
	  echo "note: DeepSpeed's CPU communication op was not built now; DeepSpeed builds it in its first CPU run"
	touch $(STAMP)

# The main job on built-in synthetic data: data set -> checks -> crop detector (few epochs) -> training -> evaluation
# with the detector's boxes (the paper's protocol; mask boxes beside it) -> MLflow, then the real-time path: the best
# demo run exported to ONNX (+INT8) with the detector and registered, infer on TEST frames. Run again, it replaces its
# own run and export (--overwrite: train.py and export refuse a folder holding earlier results otherwise).
demo: $(STAMP) $(DEMO)/.complete
	$(BIN)/pico-dist check-data $(DEMO)
	$(BIN)/pico-dist data-summary $(DEMO)
	$(BIN)/pico-dist train-detector --data $(DEMO) --out runs/demo/detector --epochs 16 --threads 1
	MLFLOW_TRACKING_URI=$${MLFLOW_TRACKING_URI:-sqlite:///$(CURDIR)/mlflow.db} \
	  $(BIN)/accelerate launch --num_processes 1 --num_machines 1 --mixed_precision no --dynamo_backend no \
	  train.py --config configs/demo.yaml --overwrite data.root=$(DEMO) eval.detector=runs/demo/detector
	MLFLOW_TRACKING_URI=$${MLFLOW_TRACKING_URI:-sqlite:///$(CURDIR)/mlflow.db} \
	  $(BIN)/pico-dist export --experiment pico-demo --metric val/loss --mode min \
	  --detector runs/demo/detector --int8 --out runs/demo/export --overwrite
	$(BIN)/pico-dist infer --model runs/demo/export --images $(DEMO)/LND/TEST/image --max-frames 8 --out runs/demo/infer
	@echo "Results: runs/demo/eval/results.md; poses and drawings: runs/demo/infer; browse the run: $(BIN)/mlflow ui --backend-store-uri sqlite:///$(CURDIR)/mlflow.db"

$(DEMO)/.complete: $(STAMP)
	$(BIN)/pico-dist synth --out $(DEMO) --tools LND --train 240 --test 40 --test-occ 40 --workers 2
	touch $@

# The paper's Table 2 on the synthetic benchmark (6 presets x 3 seeds, LND), data to report and goal figures (the wall
# time of each part measured: benchmarks/results/ablation/ablation_goals.md); RESUME=1 continues an interrupted run.
# ABLATION_OUT: where data, runs and MLflow go.
ABLATION_OUT ?= runs/ablation
ablation: $(STAMP)
	$(BIN)/python benchmarks/ablation.py --out $(ABLATION_OUT) $(if $(RESUME),--resume) --commit-results

# The loss-weight search at the same budget (after `make ablation`, on its data): TPE + ASHA for 60 minutes
# (MINUTES=N: another search budget; TRIALS=N: that many trials), then the best weights against the paper's over 3 seeds.
# REUSE=DIR: take the search and the paper arm from an earlier run's results folder; run only the searched arm.
loss-weights: $(STAMP)
	$(BIN)/python benchmarks/loss_weights.py --out $(ABLATION_OUT) $(if $(RESUME),--resume) \
	  $(if $(MINUTES),--minutes $(MINUTES)) $(if $(TRIALS),--trials $(TRIALS)) $(if $(REUSE),--reuse $(REUSE)) --commit-results

# The docs site (mkdocs.yml): strict, so a broken link or anchor fails; the config reference and the benchmarks page
# are generated at build time (docs/gen_pages.py). The two variables silence MkDocs 2 / Material banners.
MKDOCS := NO_MKDOCS_2_WARNING=1 DISABLE_MKDOCS_2_WARNING=true $(BIN)/mkdocs
docs: $(STAMP)
	$(MKDOCS) build --strict

test: lint typecheck
	$(MKDOCS) build --strict --site-dir $(or $(TMPDIR),/tmp)/pico-site
	$(BIN)/pytest

test-fast: $(STAMP)
	$(BIN)/pytest -m "not slow"

# ruff over the whole tree (sweeps/ and scripts/ included).
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

# mypy over pico_dist/ ([tool.mypy] in pyproject.toml); its cache in .mypy_cache/ makes a rerun take seconds.
typecheck: $(STAMP)
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python benchmarks/data_pipeline.py
	$(BIN)/python benchmarks/step_cost.py
	$(BIN)/python benchmarks/train_throughput.py
	$(BIN)/python benchmarks/pose_priors.py
	$(BIN)/python benchmarks/accuracy.py
	$(BIN)/python benchmarks/sweep_overhead.py
	$(BIN)/python benchmarks/process_start.py
	OMP_NUM_THREADS=1 $(BIN)/python benchmarks/nearest_points.py
	$(BIN)/python benchmarks/detector_choice.py
	$(BIN)/python benchmarks/latency.py
	$(BIN)/python benchmarks/ort_spinning.py
	$(BIN)/python benchmarks/frame_decoding.py
	$(BIN)/python benchmarks/occlusion_augment.py
	$(BIN)/python benchmarks/occluded_split.py
	$(BIN)/python benchmarks/ablation_budget.py

clean:
	rm -rf $(VENV) data/demo runs/demo benchmarks/results .pytest_cache .mypy_cache site
