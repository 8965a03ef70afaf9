# The two set-up commands of the README: `make demo` and `make test`. Both create .venv and install
# the project into it first (again only when pyproject.toml changes).
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev,baselines,render,ray,dmc,metaworld]"
	touch $(STAMP)

# The main job: the oracle/random table, then short PEARL and known-task SAC (the upper bound) runs on
# Wheel-Dir-Goal (balanced reward, `demo` preset, one after the other with both cores each), and
# their report beside the committed reference runs at `fast` (3 seeds each of PEARL, Modular PEARL and
# known-task SAC) and at the yardstick's budget, `long` (3 seeds each of known-task SAC, of PEARL in
# oyster's config, the demo's, of PEARL's belief variant with relabelling across types, and of Modular
# PEARL): what a short run does, and what 30k and 180k gradient steps reach. About 8 minutes on 2 cores. runs/demo is remade
# each time.
DEMO := runs/demo
DEMO_ENV := --env mtbench/WheelDirGoal-v0 --preset demo --seed 0 --set reward_mode=balanced
DEMO_REFERENCE := $(wildcard $(foreach a,pearl mpearl kt,reports/runs/$(a)-WheelDirGoal-balanced-fast-s?)) \
  $(wildcard reports/runs/kt-WheelDirGoal-balanced-long-fp32-s? reports/runs/pearl-WheelDirGoal-balanced-long-bf16-s? \
    reports/runs/pearl-WheelDirGoal-balanced-fast-hold25-relabel4any-sup3000-belief-it360-s? \
    reports/runs/mpearl-WheelDirGoal-balanced-long-bf16-s?)
demo: $(STAMP)
	$(BIN)/mtbench demo
	rm -rf $(DEMO)
	OMP_WAIT_POLICY=PASSIVE $(BIN)/mtbench train pearl $(DEMO_ENV) --out $(DEMO)/pearl
	OMP_WAIT_POLICY=PASSIVE $(BIN)/mtbench train known-task-sac $(DEMO_ENV) --out $(DEMO)/known-task-sac
	$(BIN)/mtbench report $(DEMO)/pearl $(DEMO)/known-task-sac $(DEMO_REFERENCE) -o $(DEMO)/report --title "make demo: PEARL and the upper bound on Wheel-Dir-Goal, a short run [demo] against the committed runs at fast and at the yardstick budget, long"

test: $(STAMP)
	MUJOCO_GL=egl $(BIN)/python -m pytest -q --durations=15

bench: $(STAMP)
	MUJOCO_GL=egl OMP_WAIT_POLICY=PASSIVE $(BIN)/python -m pytest benchmarks -q -s --benchmark-columns=mean,stddev,rounds

clean:
	rm -rf $(VENV) .pytest_cache .benchmarks
