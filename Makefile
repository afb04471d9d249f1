# One set-up path for both Quickstart commands. Each target is quick when already set up.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMPS := .setup-stamps
GRID ?= default
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl
export NUMBA_CACHE_DIR ?= $(HOME)/.cache/gap_rl/numba

.PHONY: setup test test-fast grid clean-setup

setup: $(STAMPS)/system $(STAMPS)/venv $(STAMPS)/numba

$(STAMPS)/system: scripts/install_system_packages.sh
	bash scripts/install_system_packages.sh
	@mkdir -p $(STAMPS) && touch $@

$(STAMPS)/venv: pyproject.toml scripts/check_disk_space.sh
	test -x $(PY) || bash scripts/check_disk_space.sh $(abspath $(VENV)) 12
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[dev]"
	@mkdir -p $(STAMPS) && touch $@

# robosuite renders garbage frames while numba compiles its kernels: compile them now.
$(STAMPS)/numba: $(STAMPS)/venv scripts/warm_numba_cache.py
	$(PY) scripts/warm_numba_cache.py
	@touch $@

# The whole suite, slow simulator tests included (what CI runs).
test: setup
	$(PY) -m pytest -q

# Unit tests only, for the edit-test loop.
test-fast: setup
	$(PY) -m pytest -q -m "not slow"

# The main job: the experiment grid (default: configs/grids/default.yaml), then its report.
# Two worker processes use a 2-core machine best; the launcher gives each its share of the
# cores (one thread each there; OMP_NUM_THREADS overrides).
WORKERS ?= 2
grid: setup
	$(PY) bench/run.py --grid $(GRID) --workers $(WORKERS)

clean-setup:
	rm -rf $(STAMPS)
