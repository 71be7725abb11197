VENV := .venv
PY := $(VENV)/bin/python
# The ROS 2 Jazzy wheels hold CPython 3.11 extension modules (tagged py3-none-any all the same):
# another Python installs them, and rclpy then fails to import.
PYTHON ?= $(shell command -v python3.11 2>/dev/null || echo python3)
LINT_PATHS := hdb_collab test bench

# Refuse any Python but 3.11 at once, before a venv is made or a package installed.
CHECK_PYTHON = @$(PYTHON) -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' || { \
	echo "hdb_collab needs Python 3.11 (the ROS 2 Jazzy wheels hold CPython 3.11 modules);" \
		"$(PYTHON) is $$($(PYTHON) --version 2>&1): make PYTHON=/path/to/python3.11" >&2; exit 1; }

.PHONY: test demo demo-handover bench bench-core bench-scale bench-deep bench-live bench-reliability lint lock clean

# One stamp for the whole environment: rebuilt when the pins or the build definition change.
# constraints.txt pins every package installed, the dependencies' own dependencies too.
$(VENV)/.installed: requirements.txt constraints.txt setup.py
	$(CHECK_PYTHON)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -r requirements.txt -c constraints.txt
	$(PY) -m pip install --no-deps -e .
	touch $@

test: $(VENV)/.installed
	$(PY) -m pytest

# Through hdb_collab.entry: a Ctrl-C while the demo imports (a second or two) is one line, not a traceback.
# ARGS: the demo's own options (make demo ARGS='--method hdb_track').
ARGS ?=
demo: $(VENV)/.installed
	$(PY) -m hdb_collab.entry hdb_collab.demo $(ARGS)

demo-handover: $(VENV)/.installed
	$(PY) -m hdb_collab.entry hdb_collab.demo_handover $(ARGS)

# Every benchmark: bench/results/{core,scale,deep_tree,live}.json and bench/results/scaling.png (not
# tests: the figures depend on the machine and its load; nothing here fails because the machine is slow).
bench: bench-core bench-scale bench-deep bench-live

bench-core: $(VENV)/.installed
	$(PY) bench/core.py

bench-scale: $(VENV)/.installed
	$(PY) bench/scale.py

bench-deep: $(VENV)/.installed
	$(PY) bench/deep_tree.py

bench-live: $(VENV)/.installed
	$(PY) bench/live.py
	$(PY) bench/live.py --realtime-priority 20 --cpu-dma-latency 0 --out bench/results/live_realtime.json
	$(PY) bench/node_compute.py

# The reliability suite's load tests alone (they also run in make test), figures in bench/results/.
bench-reliability: $(VENV)/.installed
	HDB_RELIABILITY_RESULTS=bench/results/reliability.json $(PY) -m pytest -p no:cacheprovider test/reliability/test_load.py

lint: $(VENV)/.installed
	$(VENV)/bin/ruff check $(LINT_PATHS)
	$(VENV)/bin/ruff format --check $(LINT_PATHS)

clean:
	rm -rf $(VENV) build install log *.egg-info .pytest_cache .hypothesis .ruff_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +

# After changing requirements.txt: every package of a fresh install of it, pinned in constraints.txt,
# with the Python the venv is made with; written whole or not at all.
lock:
	$(CHECK_PYTHON)
	rm -rf /tmp/hdb_collab_lock && $(PYTHON) -m venv /tmp/hdb_collab_lock
	/tmp/hdb_collab_lock/bin/pip install -r requirements.txt
	{ echo "# Every package of a fresh install of requirements.txt, pinned (make lock writes it): a new release"; \
	  echo "# of a dependency's own dependency cannot change what a fresh machine installs."; \
	  /tmp/hdb_collab_lock/bin/pip freeze; } > constraints.txt.new
	mv constraints.txt.new constraints.txt
	rm -rf /tmp/hdb_collab_lock
