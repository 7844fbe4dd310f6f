# Set-up is part of every target: a fresh machine needs only Python >= 3.11 and a C compiler.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DOCS_STAMP := $(VENV)/.installed-docs
# The exact versions the test suite passed with (CI runs `make test`, so it installs these);
# `pip install .` keeps pyproject.toml's ranges. `make lock` writes it anew from pyproject.toml.
LOCK := requirements.lock

.PHONY: demo demo-parallel demo-fleet test bench docs lock clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml $(LOCK) | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet --constraint $(LOCK) -e ".[test]"
	touch $(STAMP)

$(DOCS_STAMP): pyproject.toml $(LOCK) | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet --constraint $(LOCK) -e ".[docs]"
	touch $(DOCS_STAMP)

# Resolve pyproject.toml's dependencies (with the test and docs extras) to the newest versions that
# satisfy them and pin those; then run `make test` and `make docs` before committing the new lock.
lock: | $(BIN)/python
	$(BIN)/python -m pip install --quiet pip-tools
	$(BIN)/pip-compile --quiet --extra test --extra docs --strip-extras --no-emit-index-url --no-emit-find-links --output-file $(LOCK) pyproject.toml

KR15 := datasets/kuka_kr15/model.yaml
DEMO := build/demo
NOISE := --torque-noise 0.01 --position-noise 1e-5 --encoder-counts 1048576

# The main job on bundled data: the KR15's base parameters; an exciting trajectory designed in
# its work cell; a closed-loop run along it simulated with realistic noise and identified; the
# fit validated on a second, random multisine log.
demo: $(STAMP)
	$(BIN)/ident model $(KR15)
	mkdir -p $(DEMO)
	$(BIN)/ident design $(KR15) --obstacles datasets/kuka_kr15/obstacles.yaml --starts 1 --out $(DEMO)/design.json --plot $(DEMO)/design.png --force
	$(BIN)/ident simulate $(KR15) --trajectory $(DEMO)/design.json --closed-loop --duration 30 --seed 1 $(NOISE) --out $(DEMO)/kr15_fit.mcap --force
	$(BIN)/ident simulate $(KR15) --trajectory multisine --seed 2 $(NOISE) --out $(DEMO)/kr15_val.mcap --force
	$(BIN)/ident fit $(DEMO)/kr15_fit.mcap --model $(KR15) --out $(DEMO)/fit.json --force
	$(BIN)/ident validate $(DEMO)/fit.json $(DEMO)/kr15_val.mcap --out $(DEMO)/validation.json --plot $(DEMO)/validation.png --force

DELTA := datasets/delta/model.yaml
PDEMO := build/demo-parallel

# A parallel robot end to end: the Delta's loops and base parameters; an excitation designed on
# its arms (away from singularities); a closed-loop run along it identified and validated on a
# platform multisine (inverse kinematics to the arm angles).
demo-parallel: $(STAMP)
	$(BIN)/ident model $(DELTA)
	mkdir -p $(PDEMO)
	$(BIN)/ident design $(DELTA) --starts 1 --out $(PDEMO)/design.json --plot $(PDEMO)/design.png --force
	$(BIN)/ident simulate $(DELTA) --trajectory $(PDEMO)/design.json --closed-loop --duration 30 --seed 1 $(NOISE) --out $(PDEMO)/delta_fit.mcap --force
	$(BIN)/ident simulate $(DELTA) --trajectory multisine --base-frequency 0.25 --duration 20 --seed 2 $(NOISE) --out $(PDEMO)/delta_val.mcap --force
	$(BIN)/ident fit $(PDEMO)/delta_fit.mcap --model $(DELTA) --estimator wls --out $(PDEMO)/fit.json --force
	$(BIN)/ident validate $(PDEMO)/fit.json $(PDEMO)/delta_val.mcap --out $(PDEMO)/validation.json --plot $(PDEMO)/validation.png --force

PP2 := datasets/pick_and_place_2dof/model.yaml
FLEET := build/demo-fleet

# A fleet: 12 simulated pick-and-place robots fitted on two dates, two of them with one friction
# coefficient raised by 50 % from the second date on (wear); the report flags them. The second
# run finds every fit up to date.
demo-fleet: $(STAMP)
	$(BIN)/python datasets/simulate_fleet.py $(PP2) $(FLEET)/manifest.csv --robots 12 --dates 2
	$(BIN)/ident fleet $(FLEET)/manifest.csv --out $(FLEET)/out --workers 2
	$(BIN)/ident fleet $(FLEET)/manifest.csv --out $(FLEET)/out

test: $(STAMP)
	$(BIN)/python -m pytest

# The documentation site (mkdocs.yml, pages under docs/) into build/site; a warning (a broken link,
# a page missing from the navigation) fails the build.
docs: $(DOCS_STAMP)
	$(BIN)/mkdocs build --strict --site-dir build/site

bench: $(STAMP)
	$(BIN)/python bench/startup.py
	$(BIN)/python bench/regressor.py
	$(BIN)/python bench/design.py
	$(BIN)/python bench/read.py
	$(BIN)/python bench/fit.py
	$(BIN)/python bench/parallel.py
	$(BIN)/python bench/physical.py
	$(BIN)/python bench/frame.py
	$(BIN)/python bench/fleet.py
	$(BIN)/python bench/defaults.py
	$(BIN)/python bench/calibration.py
	$(BIN)/python bench/stribeck.py
	$(BIN)/python bench/task_space.py
	$(BIN)/python bench/closed_loop.py --quick

clean:
	rm -rf $(VENV) build *.egg-info
