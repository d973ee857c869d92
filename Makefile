# Two commands on a machine with only Python 3.11:  make test  /  make demo
# Both create .venv when it is missing, install the pinned dependencies, and
# (re)install this package whenever its sources or config change.
PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV   ?= .venv
BIN    := $(VENV)/bin
PIP    := $(BIN)/python -m pip --disable-pip-version-check
DEPS   := $(VENV)/.deps-stamp
PKG    := $(VENV)/.package-stamp
SOURCES := setup.py setup.cfg package.xml $(shell find quad_sim quad_smc config launch resource -type f \
             ! -path '*__pycache__*' ! -name '*.nb[ic]' 2>/dev/null)
PYTEST_ARGS ?=

.PHONY: install test test-fast demo bench clean

install: $(PKG)

$(DEPS): requirements.txt
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet -r requirements.txt
	@touch $@

# A regular (not editable) install: pip then puts the console scripts on the
# venv's PATH, while colcon honours setup.cfg and puts them in lib/quad_smc.
$(PKG): $(DEPS) $(SOURCES)
	$(PIP) install --quiet --no-deps --no-build-isolation --force-reinstall .
	@rm -rf build quad_smc.egg-info
	@touch $@

test: $(PKG)
	$(BIN)/python -m pytest $(PYTEST_ARGS)

# Everything that starts no node process (markers unit and node, test/conftest.py): the fast loop.
test-fast: $(PKG)
	$(BIN)/python -m pytest -m "unit or node" $(PYTEST_ARGS)

demo: $(PKG)
	$(BIN)/quad-smc fly --mission waypoints

bench: $(PKG)
	$(PIP) install --quiet -r requirements-bench.txt
	$(BIN)/python bench/run.py

clean:
	rm -rf $(VENV) build *.egg-info
