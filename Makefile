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
	$(BIN)/python -m pip install --quiet -e ".[dev,baselines]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/mtbench demo

test: $(STAMP)
	MUJOCO_GL=egl $(BIN)/python -m pytest -q

bench: $(STAMP)
	MUJOCO_GL=egl OMP_WAIT_POLICY=PASSIVE $(BIN)/python -m pytest benchmarks -q -s --benchmark-columns=mean,stddev,rounds

clean:
	rm -rf $(VENV) .pytest_cache .benchmarks
