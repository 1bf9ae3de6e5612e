# Quick start:  make run   (set up, then open the GUI on the simulated rig; without a screen,
#                           the GUI's offscreen self-demonstration, then make run-cli)
#               make test  (set up, then lint, check layering and run the tests)
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
OUT    ?= out
SHARED := ../shared/data/merl_nbrdf.zip

.PHONY: setup run run-cli gui-demo screenshots test lint format bench bundle bundle-check clean

$(BIN)/brdflab: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $@

setup: $(BIN)/brdflab

# The operator's GUI on the simulated rig. Without a display (CI, SSH) Qt cannot open a
# window, so the GUI demonstrates itself offscreen instead (a whole simulated session clicked
# through its widgets, a screenshot per page), and then the headless pipeline runs.
run: setup
	@if [ -n "$$DISPLAY$$WAYLAND_DISPLAY" ]; then \
	  $(BIN)/brdflab gui --rig sim; \
	else \
	  echo "== No display (DISPLAY and WAYLAND_DISPLAY unset): the GUI's self-demonstration, offscreen"; \
	  $(MAKE) --no-print-directory gui-demo && $(MAKE) --no-print-directory run-cli; \
	fi

# The GUI clicking through a simulated session offscreen: screenshots and the session in $(OUT)/.
# On sim-small (the sim rig's bench with a small camera): the 5 Mpx camera of --rig sim
# renders and processes ~5 s a photo, past the demo's two minutes.
gui-demo: setup
	@mkdir -p $(OUT)
	rm -rf $(OUT)/session-gui $(OUT)/screenshots
	QT_QPA_PLATFORM=offscreen $(BIN)/brdflab gui --rig sim-small --demo \
	  --screenshots $(OUT)/screenshots --session $(OUT)/session-gui

# The README's screenshots, from the demo.
screenshots: gui-demo
	cp $(OUT)/screenshots/gui-*.png docs/images/

# The main job, headless: make a material, inspect and preview it, decode a real MERL material
# from the shared Neural-BRDF networks, build a plan, reconstruct that material from the plan's
# bins and compare it with its full table, then measure one on the simulated rig and
# reconstruct it. The rig is sim-small (sim's bench with a 320×240 camera): the plan's ~240 arm
# angles take some 5 s each on the 5 Mpx camera of --rig sim.
run-cli: setup
	@mkdir -p $(OUT)
	$(BIN)/brdflab synth ggx --param roughness=0.15 --param fresnel=gold --param diffuse=0.05 --out $(OUT)/ggx.binary
	$(BIN)/brdflab info $(OUT)/ggx.binary
	$(BIN)/brdflab render $(OUT)/ggx.binary --view sphere --out $(OUT)/ggx-sphere.png
	$(BIN)/brdflab render $(OUT)/ggx.binary --view slice --out $(OUT)/ggx-slice.png
	$(BIN)/brdflab render $(OUT)/ggx.binary --view polar --out $(OUT)/ggx-polar.png
	@if [ -f $(SHARED) ]; then \
	  echo "== MERL's gold-paint, decoded from the shared Neural-BRDF networks, and its lit sphere" && \
	  $(BIN)/brdflab import-nbrdf $(SHARED) --name gold-paint --out $(OUT) && \
	  $(BIN)/brdflab render $(OUT)/gold-paint.binary --view sphere --out $(OUT)/gold-paint-sphere.png; \
	else echo "($(SHARED) not found: skipping the MERL material)"; fi
	@echo "== A CWB plan of the bins the simulated rig measures, on a 16x16x32 grid"
	$(BIN)/brdflab corpus build --source synthetic:12 --grid 16x16x32 --out $(OUT)/corpus
	$(BIN)/brdflab analyze --corpus $(OUT)/corpus --out $(OUT)/plans --lincomb-n 0 --rig sim-small
	@if [ -f $(SHARED) ]; then \
	  echo "== gold-paint (a test material of the paper, not in the corpus) sampled at the plan's bins," && \
	  echo "   reconstructed, and compared with its own full 16x16x32 table: the two should agree where" && \
	  echo "   the rig measures (compare: θd below the 78.5° grazing limit); evaluate scores every bin," && \
	  echo "   the grazing ones too, where the solve only extrapolates" && \
	  $(BIN)/brdflab import-nbrdf $(SHARED) --name gold-paint --grid 16x16x32 \
	    --out $(OUT)/gold-paint-16x16x32.binary && \
	  $(BIN)/brdflab evaluate --truth $(OUT)/gold-paint-16x16x32.binary --plan $(OUT)/plans/cwb.npz \
	    --method cwb --out $(OUT)/gold-paint-cwb.binary && \
	  $(BIN)/brdflab compare $(OUT)/gold-paint-cwb.binary $(OUT)/gold-paint-16x16x32.binary \
	    --max-theta-d 78.5; \
	fi
	@echo "== A measurement on the simulated rig (Modbus turntable, Zaber stage, DNG camera) at that plan"
	rm -rf $(OUT)/session
	$(BIN)/brdflab scan --rig sim-small --plan $(OUT)/plans/cwb.npz --session $(OUT)/session --instant \
	  --material "ggx(roughness=0.2,fresnel=gold)"
	@echo "== The paper's CWB solve over the bins the rig reaches, extrapolated beyond them by pull-push"
	$(BIN)/brdflab reconstruct $(OUT)/session --method cwb --out $(OUT)/scanned.binary
	$(BIN)/brdflab synth ggx --param roughness=0.2 --param fresnel=gold --grid 16x16x32 --out $(OUT)/scanned-truth.binary
	@echo "== Scored where the rig measures (θd below the 78.5° grazing limit), then over every bin"
	$(BIN)/brdflab compare $(OUT)/scanned.binary $(OUT)/scanned-truth.binary --max-theta-d 78.5
	$(BIN)/brdflab compare $(OUT)/scanned.binary $(OUT)/scanned-truth.binary
	$(BIN)/brdflab render $(OUT)/scanned.binary --view sphere --out $(OUT)/scanned-sphere.png
	@echo "Results in $(OUT)/ (the GUI: make run on a machine with a screen, or $(BIN)/brdflab gui --rig sim)"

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

# A PyInstaller desktop bundle (about 100 s; outside `make test`), and its offscreen check.
bundle: setup
	packaging/build.sh

bundle-check: bundle
	packaging/check.sh

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .ruff_cache *.egg-info
