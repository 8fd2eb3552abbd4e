# The two commands that do all set-up on a fresh machine: `make run` and `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
export MUJOCO_GL ?= egl
export PIP_DISABLE_PIP_VERSION_CHECK = 1

.PHONY: setup browser run test test-latest lock lint bench docs docker-check clean

# constraints.txt pins every package to the versions the suite passed with, pip included, so
# a fresh clone next month installs what was tested (torch is the CPU build on this disk).
# --no-compile: Python writes each module's bytecode the first time it is imported instead of pip
# compiling every file of every package (torch's ~3,000); the set-up took 103 s with it and 61 s
# without on this 2-core machine (warm disk cache), the first import ~4 s more, once.
$(VENV)/.installed: pyproject.toml constraints.txt
	python3 -m venv $(VENV)
	$(PIP) install -q --no-compile -c constraints.txt pip
	$(PIP) install -q --no-compile -c constraints.txt torch==2.13.0
	$(PIP) install -q --no-compile -c constraints.txt -e '.[dev,docs]'
	touch $@

setup: $(VENV)/.installed

# Debian's Chromium for the browser tests (driven by Playwright; never a downloaded build).
browser:
	@command -v chromium >/dev/null 2>&1 || { \
	  echo "installing Debian's chromium for the browser tests"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; }

run: setup
	$(VENV)/bin/manway serve

# The whole suite on TEST_WORKERS pytest-xdist processes (tests/conftest.py keeps the tests that
# share a fixture on one worker and starts the long ones first; 0 runs it serially). Two, one a
# core: from a fresh clone at load 1-7 the suite took 13:00 on 2 workers against 18:29 serially;
# at -n 4 and load 13-18 the wall-clock-bound tests timed out. The suite is CPU-bound
# (~1,100 CPU-s), so more workers than cores buy nothing.
TEST_WORKERS ?= 2
test: setup browser
	$(PY) -m pytest -n $(TEST_WORKERS)

# The newest versions pyproject.toml allows, in a venv of their own, then the whole suite: the
# next MuJoCo, numpy or torch is caught here, not by a user. It prints what it installed.
LATEST ?= .venv-latest
test-latest: browser
	rm -rf $(LATEST)
	python3 -m venv $(LATEST)
	$(LATEST)/bin/python -m pip install -q --upgrade pip
	$(LATEST)/bin/python -m pip install -q torch==2.13.0
	$(LATEST)/bin/python -m pip install -q --upgrade --upgrade-strategy eager -e '.[dev,docs]'
	$(LATEST)/bin/python -m pip freeze --exclude-editable | grep -iE '^(mujoco|numpy|torch|open3d|ompl|scipy|fastapi|pydantic|viser)=='
	$(LATEST)/bin/python -m pytest -n $(TEST_WORKERS)

# After a green `make test-latest`, take its versions: make lock VENV=.venv-latest
lock:
	{ echo "# The versions the suite passed with (make test installs exactly these; make lock rewrites this"; \
	  echo "# file from .venv; make test-latest tries the newest that pyproject.toml allows)."; \
	  $(PIP) freeze --all --exclude-editable | grep -v '^manway'; } > constraints.txt

lint: setup
	$(VENV)/bin/ruff check .

bench: setup
	$(VENV)/bin/manway bench twin --json

# The documentation site into site/ (mkdocs from the docs extra; its built-in theme, nothing
# fetched): the results pages' tables are rendered from the benches' JSON in docs/.
docs: setup
	$(VENV)/bin/mkdocs build --strict --site-dir site

# Build the image (a base from Debian's packages where no registry is reachable), start it,
# run a task step through it, stop it: docker/README.md. Needs a Docker engine.
docker-check: setup
	PYTHON=$(PY) tools/docker_check.sh

clean:
	rm -rf $(VENV) .venv-latest *.egg-info site
