# User-facing targets. Each creates .venv on first use and installs handpose into it.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
OUT    ?= out

.PHONY: demo test bench lint docs clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

# demo needs the package and the plot and sim extras; test needs the test extra too
$(VENV)/.demo: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e '.[plot,sim]'
	touch $@

$(VENV)/.test: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e '.[test,plot,sim,batch]'
	touch $@

# docs needs the package (mkdocstrings reads its source) and the docs extra
$(VENV)/.docs: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e '.[docs]'
	touch $@

# the demo scenes: each gives out/<scene>.json, .html (3-D page) and .png (posture map); the
# friction scene is also simulated in MuJoCo (its page plays the motion); then a plan of the
# egg from its mesh alone
SCENES := box paper_isosceles box_friction

demo: $(VENV)/.demo
	@mkdir -p $(OUT)
	@for s in $(SCENES); do \
	  echo "== $$s"; \
	  check=""; [ $$s = box_friction ] && check="--check"; \
	  $(BIN)/handpose solve examples/$$s.toml $$check --json $(OUT)/$$s.json --html $(OUT)/$$s.html --plot $(OUT)/$$s.png || exit $$?; \
	done
	@echo "== plan of the egg with the Allegro hand"
	@$(BIN)/handpose plan --object egg --hand allegro_right --top 3 --json $(OUT)/egg_plan.json --html $(OUT)/egg_plan.html
	@echo "results in $(OUT)/: $(foreach s,$(SCENES),$(s).json $(s).html $(s).png) egg_plan.json egg_plan.html"

test: $(VENV)/.test
	$(BIN)/python -m pytest

bench: $(VENV)/.test
	$(BIN)/python bench/bench_core.py
	$(BIN)/python bench/bench_numerics.py
	$(BIN)/python bench/bench_hand.py
	$(BIN)/python bench/bench_friction.py
	$(BIN)/python bench/bench_socp.py
	$(BIN)/python bench/bench_view.py
	$(BIN)/python bench/bench_check.py
	$(BIN)/python bench/bench_plan.py
	$(BIN)/python bench/bench_batch.py
	$(BIN)/python bench/bench_first_run.py

lint: $(VENV)/.test
	$(BIN)/python -m pip install -q ruff mypy
	$(BIN)/ruff check src tests bench objects docs/hooks
	$(BIN)/ruff format --check src tests bench objects docs/hooks
	$(BIN)/mypy src

# the documentation site, into site/ (open site/index.html); --strict: a warning (a broken
# link or anchor, a name the API reference cannot resolve) fails the build
docs: $(VENV)/.docs
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

clean:
	rm -rf $(OUT) build dist site .pytest_cache
