# mmdesign: every target bootstraps its own virtual environment (.venv) on a fresh machine.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
IDENTIFIED := specs/reactor_identified.yaml
LINEARIZED := specs/reactor_linearized.yaml
# The three-tank identified from its plant: section (issue 19: MIMO identification), beside its linearised source
MIMO_IDENTIFIED := specs/three_tank_identified.yaml
# Every spec in specs/, SISO and MIMO (issue 19: the MIMO examples live beside the SISO ones; specs/mimo/
# keeps links to them under the paths of before)
SPECS := $(sort $(wildcard specs/*.yaml) $(IDENTIFIED) $(LINEARIZED) $(MIMO_IDENTIFIED))
# The design reports show the Cortex-M4F figures of the last `make firmware` run (docs/firmware.json).
FIRMWARE_JSON := $(if $(wildcard docs/firmware.json),--firmware docs/firmware.json)

.PHONY: all venv generate test test-fast bench bench-campaign bench-design bench-detection observers firmware plots campaign schema clean report-screenshots

all: generate

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

## generate: design, render, compile and verify every spec in specs/ (SISO and MIMO) into generated/<name>/, then package each as generated/<name>/<name>.fmu (FMI 2.0, verified through FMPy; the .fmu holds a
## binary built here, so it is rebuilt, not committed: .gitignore)
generate: $(STAMP) $(IDENTIFIED) $(LINEARIZED) $(MIMO_IDENTIFIED)
	@for s in $(SPECS); do $(PY) -m mmdesign generate $$s $(FIRMWARE_JSON) && $(PY) -m mmdesign fmu $$s || exit $$?; done

# The linearised reactor: the Jacobian local models of the same plant at the activation centers, each
# at its operating point (mmdesign linearize, deterministic like the identification).
$(LINEARIZED): specs/reactor_plant.yaml mmdesign/linearize.py mmdesign/plant/simulator.py mmdesign/specwrite.py \
		mmdesign/keys.py | $(STAMP)
	$(PY) -m mmdesign linearize specs/reactor_plant.yaml --out $@

# The identified reactor is rewritten only when its source or the identification code changes
# (the run is seeded and deterministic: the same inputs give the same file). The excitation
# record is kept as the recorded-data example, specs/data/reactor_excite.csv.
$(IDENTIFIED): specs/reactor_plant.yaml $(wildcard mmdesign/identify/*.py mmdesign/plant/*.py) mmdesign/model.py \
		mmdesign/validate.py mmdesign/keys.py mmdesign/specwrite.py mmdesign/expr.py | $(STAMP)
	$(PY) -m mmdesign identify specs/reactor_plant.yaml --excite --out $@ --record specs/data/reactor_excite.csv

# The identified three-tank, the same way (seeded, deterministic): one MIMO model per center (B 3 x 2, C 3 x 3)
# by output error from an excitation of both pumps about the operating points; its record is kept too.
$(MIMO_IDENTIFIED): specs/three_tank_plant.yaml $(wildcard mmdesign/identify/*.py mmdesign/plant/*.py) \
		mmdesign/model.py mmdesign/model_mimo.py mmdesign/validate.py mmdesign/keys.py mmdesign/specwrite.py \
		mmdesign/expr.py | $(STAMP)
	$(PY) -m mmdesign identify specs/three_tank_plant.yaml --excite --out $@ --record specs/data/three_tank_excite.csv

## test: the whole test suite
test: $(STAMP)
	$(PY) -m pytest -q

## test-fast: the tests not marked slow (under a minute): no large designs, PIL, sweeps or campaigns
test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

## schema: the shipped JSON Schema (mmdesign/spec.schema.json) and docs/spec.md's key tables, from mmdesign/keys.py
schema: $(STAMP)
	$(PY) -m mmdesign.keys

## plots: the closed-loop figures of both shipped examples, committed under docs/
plots: $(STAMP)
	$(PY) -m mmdesign simulate specs/numerical.yaml --scenario step_fault --out /tmp/mmdesign-numerical.csv --plot docs/numerical_step_fault.png
	$(PY) -m mmdesign simulate specs/reactor.yaml --scenario step_fault --out /tmp/mmdesign-reactor.csv --plot docs/reactor_step_fault.png
	$(PY) -m mmdesign simulate specs/zones.yaml --scenario staircase --out /tmp/mmdesign-zones.csv --plot docs/zones_switching.png
	sed 's/^supervisor: .*/supervisor: {criterion: fictitious_reference, transfer: none, zeta: 1.0, beta: 1.0, delta: 0.1}/' specs/zones.yaml > /tmp/mmdesign-zones-locked.yaml
	$(PY) -m mmdesign simulate /tmp/mmdesign-zones-locked.yaml --scenario staircase --out /tmp/mmdesign-zones-locked.csv --plot docs/zones_locked.png

## campaign: the fault-scenario suite of both examples, off/always/gated on the nonlinear reactor
## (docs/campaign.md, one plot per case), the supervisor before and after (every shipped example's
## scenarios with the locked-in supervisor it replaced), and the Monte Carlo studies of the reactor and the tank
## over their declared uncertainty (docs/campaign/*_mc/, appended to docs/campaign.md); and on their own
## lines the MIMO specs: the three-tank's and the two-sensor reactor's Monte Carlo studies over their
## declared uncertainty (docs/campaign/three_tank_plant_mc/, reactor2_plant_mc/) and the sensor-by-sensor
## fault suite, off/always/gated, with those studies' isolation tables (docs/campaign_mimo.md, plots in
## docs/campaign/mimo/)
MC_RUNS ?= 500
MIMO_CAMPAIGN := specs/three_tank.yaml specs/three_tank_plant.yaml specs/reactor2_plant.yaml
campaign: $(STAMP)
	$(PY) -m mmdesign campaign specs/three_tank_plant.yaml --runs $(MC_RUNS) --seed 1 --workers 2 --quiet --out docs/campaign/three_tank_plant_mc
	$(PY) -m mmdesign campaign specs/reactor2_plant.yaml --runs $(MC_RUNS) --seed 1 --workers 2 --quiet --out docs/campaign/reactor2_plant_mc
	$(PY) -m mmdesign campaign $(MIMO_CAMPAIGN) --quiet --out docs/campaign_mimo.md --plots docs/campaign/mimo --studies docs/campaign/three_tank_plant_mc docs/campaign/reactor2_plant_mc
	$(PY) -m mmdesign campaign specs/reactor_identified.yaml --runs $(MC_RUNS) --seed 1 --workers 2 --quiet --out docs/campaign/reactor_identified_mc
	$(PY) -m mmdesign campaign specs/tank.yaml --runs $(MC_RUNS) --seed 1 --workers 2 --quiet --out docs/campaign/tank_mc
	$(PY) -m mmdesign campaign specs/numerical.yaml specs/reactor.yaml specs/reactor_identified.yaml --out docs/campaign.md --plots docs/campaign --locked-in specs/numerical.yaml specs/reactor.yaml specs/reactor_identified.yaml specs/zones.yaml specs/tank.yaml specs/reactor_filtered.yaml specs/reactor_plant.yaml specs/reactor_linearized.yaml specs/tanks.yaml --before docs/campaign/before --studies docs/campaign/reactor_identified_mc docs/campaign/tank_mc

## firmware: cross-compile every generated controller for Cortex-M4F; size, stack, PIL report
firmware: $(STAMP)
	$(PY) firmware/report.py

## bench: benchmarks side by side with their peers; writes docs/benchmarks.md (not part of test)
bench: $(STAMP)
	$(PY) bench/run.py
	$(PY) bench/report_bench.py

## report-screenshots: the top of every generated design report, as a person sees it (docs/report/)
report-screenshots: $(STAMP)
	$(PY) -m mmdesign.browser generated/*/report.html --out docs/report

## observers: the observer kinds side by side (uimo, pimo, filtered settings): docs/observers.md and .png
observers: $(STAMP)
	$(PY) bench/observers.py --out docs/observers.md

## bench-detection: the detector variants of docs/method.md ("Detection on the real plant") on 200
## drawn plants, on the campaign engine, and on the spec's own plant (prints the tables that docs/method.md records)
bench-detection: $(STAMP)
	$(PY) bench/detection.py --runs 200 --seed 1 --nominal

## bench-design: only the design time of the shipped examples, SISO and MIMO (a section of docs/benchmarks.md)
bench-design: $(STAMP)
	$(PY) bench/run.py --designs-only

## bench-campaign: only the Monte Carlo campaign's section of docs/benchmarks.md (bench/campaign_bench.py)
bench-campaign: $(STAMP)
	$(PY) bench/campaign_bench.py --into docs/benchmarks.md

clean:
	rm -rf build dist *.egg-info .pytest_cache
