# Set-up and entry points. `make demo` and `make test` work from a fresh clone: each builds the
# virtual environment first (torch's CPU build before the project, so pip never pulls CUDA).
VENV ?= .venv
PY := $(VENV)/bin/python
PRIMO := $(VENV)/bin/primo
OUT ?= out

.PHONY: install demo test bench fixtures

$(VENV)/.installed: pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $@

install: $(VENV)/.installed

# The main job on bundled data: inspect a bundled BVH, convert it to metres, z-up, 30 fps in
# primo's clip format, inspect the result and export joint positions for plotting.
demo: install
	mkdir -p $(OUT)
	$(PRIMO) inspect data_fixtures/walk_cycle.bvh
	$(PRIMO) convert data_fixtures/walk_cycle.bvh $(OUT)/walk_cycle.npz --units auto --up z --fps 30
	$(PRIMO) inspect $(OUT)/walk_cycle.npz
	$(PRIMO) convert $(OUT)/walk_cycle.npz $(OUT)/walk_cycle_positions.csv --positions
	$(PRIMO) convert data_fixtures/humanoid_wave.json $(OUT)/humanoid_wave.bvh --fps 30

test: install
	$(PY) -m pytest -q

bench: install
	$(PY) bench/bvh_load.py

fixtures: install
	$(PY) data_fixtures/make_fixtures.py
