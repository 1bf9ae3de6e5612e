# Quick start:  make run   (set up, then open the GUI on the simulated rig; without a screen,
#                           the GUI's offscreen self-demonstration, then make run-cli)
#               make test  (set up, then lint, check layering and run the tests)
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
OUT    ?= out
SHARED := ../shared/data/merl_nbrdf.zip

.PHONY: setup run run-cli measure gui-demo gui-measure screenshots test lint format bench bundle bundle-check clean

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
	  $(MAKE) --no-print-directory gui-demo && $(MAKE) --no-print-directory run-cli && \
	  $(MAKE) --no-print-directory measure && $(MAKE) --no-print-directory gui-measure; \
	fi

# The GUI clicking through a simulated session offscreen: screenshots and the session in $(OUT)/.
# On sim-small (the sim rig's bench with a small camera): the 5 Mpx camera of --rig sim
# renders and processes ~5 s a photo, past the demo's two minutes.
gui-demo: setup
	@mkdir -p $(OUT)
	rm -rf $(OUT)/session-gui $(OUT)/screenshots
	QT_QPA_PLATFORM=offscreen $(BIN)/brdflab gui --rig sim-small --demo \
	  --screenshots $(OUT)/screenshots --session $(OUT)/session-gui

# The GUI measuring as a lab does, offscreen, at MERL resolution on --rig sim: measure's
# photo plan picked on the Plan page, its material photographed by the 5 Mpx camera, the
# plan's method with measure's corpus on the Reconstruct page, scored against the truth;
# a screenshot per page in $(OUT)/screenshots-merl (4-6 min).
gui-measure: setup
	@if [ ! -f $(OUT)/plans-merl/photos-$(MEASURE_PHOTOS).npz ] || [ ! -f $(OUT)/$(MEASURE_MATERIAL).binary ]; then \
	  echo "gui-measure uses make measure's corpus, plan and material: run make measure first"; exit 1; fi
	rm -rf $(OUT)/session-gui-merl $(OUT)/screenshots-merl
	QT_QPA_PLATFORM=offscreen $(BIN)/brdflab gui --rig sim --demo --timeout 1200 \
	  --plans $(OUT)/plans-merl --plan photos-$(MEASURE_PHOTOS) --corpus $(OUT)/corpus-merl \
	  --material $(OUT)/$(MEASURE_MATERIAL).binary \
	  --screenshots $(OUT)/screenshots-merl --session $(OUT)/session-gui-merl

# The README's screenshots, from the GUI measuring at MERL resolution.
screenshots: setup
	$(MAKE) --no-print-directory measure && $(MAKE) --no-print-directory gui-measure
	cp $(OUT)/screenshots-merl/gui-*.png docs/images/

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

# The main job at MERL resolution, as a lab runs it: a corpus of 96 MERL materials (the paper's
# four test materials held out), a 20-photo plan chosen for the lab camera of --rig sim
# (2448x2048), one rig calibration, a scan of gold-paint (the simulated camera renders it; raws
# through rawpy, HDR, every bin of every photo), its reconstruction with the plan's method, and
# beside it the plan's ideal (the truth sampled as those photos see it). About 12 minutes on two
# cores; the corpus and the plan are kept in $(OUT)/ for the next run.
MEASURE_PHOTOS ?= 20
MEASURE_MATERIAL ?= gold-paint
measure: setup
	@if [ ! -f $(SHARED) ]; then echo "measure needs $(SHARED) (the MERL materials)"; exit 1; fi
	@mkdir -p $(OUT)
	@echo "== A corpus of the MERL materials at MERL resolution (90x90x180), the paper's four held out"
	@if [ -f $(OUT)/corpus-merl/corpus.json ]; then echo "(kept from the last run: $(OUT)/corpus-merl)"; \
	  else $(BIN)/brdflab corpus build --source nbrdf:$(SHARED) --paper-holdout --out $(OUT)/corpus-merl; fi
	@echo "== A $(MEASURE_PHOTOS)-photo plan for the lab camera of --rig sim (arm angles chosen by leave-one-material-out)"
	@if [ -f $(OUT)/plans-merl/photos-$(MEASURE_PHOTOS).npz ]; then echo "(kept from the last run: $(OUT)/plans-merl)"; \
	  else $(BIN)/brdflab analyze --corpus $(OUT)/corpus-merl --out $(OUT)/plans-merl --rig sim \
	    --photos $(MEASURE_PHOTOS) --loo-materials 8 --exchange-passes 0 --predict-materials 16; fi
	$(BIN)/brdflab plan show photos-$(MEASURE_PHOTOS) --plans $(OUT)/plans-merl
	$(BIN)/brdflab import-nbrdf $(SHARED) --name $(MEASURE_MATERIAL) --out $(OUT)/$(MEASURE_MATERIAL).binary
	@echo "== One rig calibration (sphere, arm, radiometry), reused by the scan as a lab would"
	$(BIN)/brdflab calibrate --rig sim --instant --out $(OUT)/calibration-sim.json --work $(OUT)/calibration-sim
	@echo "== The scan: $(MEASURE_MATERIAL) on the simulated lab rig at the plan's arm angles"
	rm -rf $(OUT)/session-merl
	$(BIN)/brdflab scan --rig sim --instant --plan $(OUT)/plans-merl/photos-$(MEASURE_PHOTOS).npz \
	  --material $(OUT)/$(MEASURE_MATERIAL).binary --calibration $(OUT)/calibration-sim.json --session $(OUT)/session-merl
	$(BIN)/brdflab reconstruct $(OUT)/session-merl --corpus $(OUT)/corpus-merl --out $(OUT)/$(MEASURE_MATERIAL)-measured.binary
	@echo "== The plan's ideal: the truth sampled as its photos see it, reconstructed the same way"
	$(BIN)/brdflab evaluate --truth $(OUT)/$(MEASURE_MATERIAL).binary --plan $(OUT)/plans-merl/photos-$(MEASURE_PHOTOS).npz \
	  --rig sim --corpus $(OUT)/corpus-merl --out $(OUT)/$(MEASURE_MATERIAL)-ideal.binary
	@echo "== Measured against the truth (cos-weighted RMS: what a renderer sees), then the ideal"
	$(BIN)/brdflab compare $(OUT)/$(MEASURE_MATERIAL)-measured.binary $(OUT)/$(MEASURE_MATERIAL).binary
	$(BIN)/brdflab compare $(OUT)/$(MEASURE_MATERIAL)-ideal.binary $(OUT)/$(MEASURE_MATERIAL).binary
	$(BIN)/brdflab render $(OUT)/$(MEASURE_MATERIAL)-measured.binary --view sphere --out $(OUT)/$(MEASURE_MATERIAL)-measured-sphere.png
	$(BIN)/brdflab render $(OUT)/$(MEASURE_MATERIAL).binary --view sphere --out $(OUT)/$(MEASURE_MATERIAL)-truth-sphere.png
	@echo "Measured at MERL resolution: $(OUT)/$(MEASURE_MATERIAL)-measured.binary (lit spheres: $(OUT)/$(MEASURE_MATERIAL)-*-sphere.png)"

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
