# Quick start:  make run   (set up, then run the pipeline on built-in defaults)
#               make test  (set up, then lint, check layering and run the tests)
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
OUT    ?= out
SHARED := ../shared/data/merl_nbrdf.zip

.PHONY: setup run test lint format bench clean

$(BIN)/brdflab: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $@

setup: $(BIN)/brdflab

# The main job, until the GUI lands: make a material, inspect it, preview it, and
# compare it with a real MERL material decoded from the shared Neural-BRDF networks.
run: setup
	@mkdir -p $(OUT)
	$(BIN)/brdflab synth ggx --param roughness=0.15 --param fresnel=gold --param diffuse=0.05 --out $(OUT)/ggx.binary
	$(BIN)/brdflab info $(OUT)/ggx.binary
	$(BIN)/brdflab render $(OUT)/ggx.binary --view sphere --out $(OUT)/ggx-sphere.png
	$(BIN)/brdflab render $(OUT)/ggx.binary --view slice --out $(OUT)/ggx-slice.png
	$(BIN)/brdflab render $(OUT)/ggx.binary --view polar --out $(OUT)/ggx-polar.png
	@if [ -f $(SHARED) ]; then \
	  $(BIN)/brdflab import-nbrdf $(SHARED) --name gold-paint --out $(OUT) && \
	  $(BIN)/brdflab render $(OUT)/gold-paint.binary --view sphere --out $(OUT)/gold-paint-sphere.png && \
	  $(BIN)/brdflab compare $(OUT)/ggx.binary $(OUT)/gold-paint.binary; \
	else echo "($(SHARED) not found: skipping the MERL material)"; fi
	@echo "Results in $(OUT)/"

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/lint-imports

test: lint
	QT_QPA_PLATFORM=offscreen $(BIN)/pytest -q

format: setup
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: setup
	@for b in benchmarks/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .ruff_cache *.egg-info
