# Every target installs what it needs first: `make demo` and `make test` work on a fresh clone.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
DEMO    ?= data/demo

.PHONY: setup demo test test-fast lint bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet torch==2.14.1 torchvision==0.29.1
	$(BIN)/pip install --quiet -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/pico-dist synth --out $(DEMO) --train 40 --test 12 --test-occ 12 --workers 2
	$(BIN)/pico-dist check-data $(DEMO)
	$(BIN)/pico-dist data-summary $(DEMO)

test: $(STAMP)
	$(BIN)/ruff check pico_dist tests benchmarks
	$(BIN)/pytest

test-fast: $(STAMP)
	$(BIN)/pytest -m "not slow"

lint: $(STAMP)
	$(BIN)/ruff check pico_dist tests benchmarks
	$(BIN)/ruff format --check pico_dist tests benchmarks

bench: $(STAMP)
	$(BIN)/python benchmarks/data_pipeline.py

clean:
	rm -rf $(VENV) data/demo benchmarks/results .pytest_cache
