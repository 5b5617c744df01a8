# User-facing targets. Each creates .venv on first use and installs handpose into it.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
OUT    ?= out

.PHONY: demo test bench lint clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

# demo needs the package and the plot extra; test needs the test extra too
$(VENV)/.demo: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e '.[plot]'
	touch $@

$(VENV)/.test: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e '.[test,plot]'
	touch $@

demo: $(VENV)/.demo
	@mkdir -p $(OUT)
	$(BIN)/handpose solve examples/box.toml --json $(OUT)/box.json
	$(BIN)/handpose solve examples/paper_isosceles.toml --json $(OUT)/paper_isosceles.json
	$(BIN)/handpose solve examples/box_friction.toml --json $(OUT)/box_friction.json
	@echo "results written to: $(OUT)/box.json $(OUT)/paper_isosceles.json $(OUT)/box_friction.json"

test: $(VENV)/.test
	$(BIN)/python -m pytest

bench: $(VENV)/.test
	$(BIN)/python bench/bench_core.py
	$(BIN)/python bench/bench_hand.py
	$(BIN)/python bench/bench_friction.py

lint: $(VENV)/.test
	$(BIN)/python -m pip install -q ruff
	$(BIN)/ruff check src tests bench objects
	$(BIN)/ruff format --check src tests bench objects

clean:
	rm -rf $(OUT) build dist .pytest_cache
