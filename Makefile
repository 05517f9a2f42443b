# Two entry points do all set-up on a fresh machine:
#   make study   the main job (small embedded default)
#   make test    the test suite
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-test
LINT_STAMP := $(VENV)/.installed-lint

.PHONY: study test lint bench clean upgrade-deps

# constraints.txt pins every package to the versions the suite was last run with, so a new
# release upstream cannot change a fresh install; `make upgrade-deps` moves the pins.
# $(STAMP): the package and what it needs to run (make study); $(TEST_STAMP): also the test and ray
# extras (make test: the suite runs the Ray backend too).
$(STAMP): pyproject.toml constraints.txt
	test -d $(VENV) || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q "pip==26.3.1"
	$(BIN)/pip install -q -c constraints.txt -e .
	touch $(STAMP)

$(TEST_STAMP): $(STAMP)
	$(BIN)/pip install -q -c constraints.txt -e ".[test,ray]"
	touch $(TEST_STAMP)

$(LINT_STAMP): $(STAMP)
	$(BIN)/pip install -q -c constraints.txt -e ".[lint]"
	touch $(LINT_STAMP)

study: $(STAMP)
	$(BIN)/waitr study --worlds scenarios/main --methods waitr+sl,waitr+graph,armour+graph,not+graph --workers 2 --out runs/study

# Two pytest-xdist workers (CI's 2 cores; tests/conftest.py fills the Warp kernel cache first, and
# groups the tests of a file that share a module-scoped fixture); the 15 slowest tests are printed.
test: $(TEST_STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup --durations=15

# ruff: lint (pycodestyle, pyflakes, import order) and format, settings in pyproject.toml [tool.ruff]
lint: $(LINT_STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

bench: $(STAMP)
	$(BIN)/waitr bench

clean:
	rm -rf $(VENV) build *.egg-info

# Re-resolve every dependency to the newest release pyproject.toml allows, run the suite, and
# write the new pins to constraints.txt (commit it when the suite passes).
upgrade-deps:
	rm -rf $(VENV)
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e ".[test,ray,lint]"
	$(BIN)/python -m pytest -q
	( sed -n '1,2p' constraints.txt; $(BIN)/pip freeze --exclude-editable ) > constraints.txt.new
	mv constraints.txt.new constraints.txt
	touch $(STAMP) $(TEST_STAMP) $(LINT_STAMP)
