# Two commands on a machine with nothing but Python 3.11, 3.12 or 3.13:  make test  /  make demo
# Both create .venv when it is missing, install the pinned dependencies, and
# (re)install this package whenever its sources or config change.
# PYTHON=python3.12 chooses the interpreter; by default the first of 3.11, 3.12, 3.13 found, else python3.
SUPPORTED_PYTHONS := 3.11 3.12 3.13
PYTHON ?= $(firstword $(shell for v in $(SUPPORTED_PYTHONS); do if python$$v -c "" 2>/dev/null; then echo python$$v; fi; done) python3)
VENV   ?= .venv
BIN    := $(VENV)/bin
PIP    := $(BIN)/python -m pip --disable-pip-version-check
DEPS   := $(VENV)/.deps-stamp
IFACES := $(VENV)/.interfaces-stamp
PKG    := $(VENV)/.package-stamp
SOURCES := setup.py setup.cfg package.xml $(shell find quad_sim quad_smc config launch resource -type f \
             ! -path '*__pycache__*' ! -name '*.nb[ic]' 2>/dev/null)
PYTEST_ARGS ?=
TEST_WORKERS ?= $(shell n=$$(nproc 2>/dev/null || echo 2); [ $$n -gt 4 ] && n=4; echo $$n)
FAST_SUITE := $(BIN)/python -m pytest -m "unit or node" -n $(TEST_WORKERS)

.PHONY: install check-python test test-fast test-pythons test-pythons-full demo bench figures clean

install: $(PKG)

$(DEPS): requirements.txt requirements-cluster.txt | check-python
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet -r requirements.txt -r requirements-cluster.txt
	@touch $@

VERSION_OF = -c 'import sys; print("%d.%d" % sys.version_info[:2])'
# The interpreter exists and is supported; one asked for by name is the one .venv holds.
check-python:
	@command -v $(PYTHON) >/dev/null || { echo "make: no interpreter '$(PYTHON)': install Python 3.11, 3.12 or 3.13, or set PYTHON=" >&2; exit 1; }
	@v=$$($(PYTHON) $(VERSION_OF) 2>/dev/null) || { echo "make: '$(PYTHON)' does not run (a pyenv shim of an inactive version?)" >&2; exit 1; }; \
	    case " $(SUPPORTED_PYTHONS) " in *" $$v "*) ;; \
	    *) echo "make: Python $$v ($(PYTHON)) is not supported: use 3.11, 3.12 or 3.13 (e.g. PYTHON=python3.12)" >&2; exit 1;; esac
ifneq ($(filter command line environment,$(origin PYTHON)),)
	@if test -x $(BIN)/python && [ "$$($(BIN)/python $(VERSION_OF))" != "$$($(PYTHON) $(VERSION_OF))" ]; then \
	    echo "make: $(VENV) holds Python $$($(BIN)/python $(VERSION_OF)), not $(PYTHON): make clean first, or set VENV=" >&2; exit 1; fi
endif

# The interfaces the wheels lack (tf2_msgs for /tf) and ours (quad_smc_interfaces: the actions), built into the
# venv unless an install provides them.
$(IFACES): $(DEPS) interfaces/requirements.txt $(shell find interfaces -type f ! -path '*__pycache__*')
	@$(BIN)/python -c 'import tf2_msgs.msg, quad_smc_interfaces.action' 2>/dev/null || { \
	    $(PIP) install --quiet -r interfaces/requirements.txt && $(BIN)/python interfaces/build.py $(VENV) \
	    || test $$? -eq 3; }       # 3: no compiler here; said once, and the stack flies without /tf and actions
	@touch $@

# A regular (not editable) install: pip then puts the console scripts on the
# venv's PATH, while colcon honours setup.cfg and puts them in lib/quad_smc.
$(PKG): $(DEPS) $(IFACES) $(SOURCES)
	$(PIP) install --quiet --no-deps --no-build-isolation --force-reinstall .
	@rm -rf build quad_smc.egg-info
	@touch $@

# Everything: the layers that start no node process on every core (pytest-xdist), then the graphs and
# flights one at a time, since their timing shares the machine. Exit 5 is "this selection has none here".
test: $(PKG)
	$(FAST_SUITE) --durations=25 $(PYTEST_ARGS) || test $$? -eq 5
	$(BIN)/python -m pytest -m "graph or flight" --durations=25 $(PYTEST_ARGS) || test $$? -eq 5

# Everything that starts no node process (markers unit and node, test/conftest.py): the fast loop.
test-fast: $(PKG)
	$(FAST_SUITE) $(PYTEST_ARGS)

# The other supported interpreters on this machine: a fresh venv each, the smoke tests, one short flight;
# test-pythons-full: the whole fast suite each.
test-pythons: $(PKG)
	$(BIN)/python .ci/pythons.py

test-pythons-full: $(PKG)
	$(BIN)/python .ci/pythons.py --full

demo: $(PKG)
	$(BIN)/quad-smc fly --mission waypoints

# Every figure and table of README.md and docs/ (docs/img), from the package's own commands.
figures: $(PKG)
	$(BIN)/python scripts/make_figures.py

bench: $(PKG)
	$(PIP) install --quiet -r requirements-bench.txt
	$(BIN)/python bench/run.py

clean:
	rm -rf $(VENV) build *.egg-info
