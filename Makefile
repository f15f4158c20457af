# The two commands of the README:
#   make mission   the paper's mission (closed loop), creating the environment on first use
#   make test      the test suite, creating the environment on first use
# Everything runs inside .venv, built from requirements.lock (pinned) on first use.

PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
PKGS   := auv_msgs_py auv_sim auv_planner auv_controller auv_bringup
# pip itself is pinned: the venv's bundled pip (23.x) installs these setup.py packages in the legacy
# "develop" mode, which honours setup.cfg's ament script_dir and hides the console scripts in
# .venv/lib/<pkg>/; a current pip makes PEP 660 editable installs with the scripts in .venv/bin.
PIP_VERSION := 26.3
OUT    ?= out/mission
# pytest-xdist workers of `make test`: much of the suite waits on node processes and DDS, so two
# workers overlap the waits (PYTEST_WORKERS=0: one process). Each worker claims its own ROS domain.
PYTEST_WORKERS ?= 2

export AMENT_PREFIX_PATH := $(abspath $(VENV))$(if $(AMENT_PREFIX_PATH),:$(AMENT_PREFIX_PATH))
export MPLBACKEND := Agg

.PHONY: mission test lint bench lock venv clean clean-kernels

# --overwrite: a second `make mission` replaces the first run whole when it completes (kept until then,
# put back if the new run fails); without it auv-mission refuses a folder that holds a run.
mission: $(STAMP)
	$(VENV)/bin/auv-mission --scenario paper --out $(OUT) --overwrite

test: $(STAMP)
	$(PY) -m ruff check src tests benchmarks
	$(PY) -m pytest -q -n $(PYTEST_WORKERS) tests

lint: $(STAMP)
	$(PY) -m ruff check src tests benchmarks

bench: $(STAMP)
	for b in benchmarks/*.py; do $(PY) $$b; done

venv: $(STAMP)

$(STAMP): requirements.lock tools/ament_index.py $(foreach p,$(PKGS),src/$(p)/setup.py src/$(p)/package.xml)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check pip==$(PIP_VERSION)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.lock
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation $(foreach p,$(PKGS),-e src/$(p))
	$(PY) tools/ament_index.py $(VENV) $(PKGS)
	# compile the planner's numba kernels into their on-disk cache once (~10 s), so the first plan is warm
	$(PY) -m auv_planner.kernels
	# and the campaigns' vectorised closed loop (auv_sim.fleet, ~4 s)
	$(PY) -m auv_sim.fleet
	touch $(STAMP)

# Rewrite the lock from the current venv, keeping only names that exist on PyPI.
lock:
	$(PY) tools/make_lock.py > requirements.lock

clean:
	rm -rf $(VENV) build install log out

# numba checks a cached kernel only against its own source file: after editing a kernel that kernels in other
# files call (auv_planner's lie/flow kernels, auv_msgs_py.se3_kernels), drop the caches and compile afresh.
clean-kernels:
	find src -path '*/__pycache__/*' \( -name '*.nbi' -o -name '*.nbc' \) -delete
	rm -f $(STAMP)
