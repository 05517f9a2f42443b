# Two entry points do all set-up on a fresh machine:
#   make study   the main job (small embedded default)
#   make test    the test suite
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: study test bench clean

$(STAMP): pyproject.toml
	test -d $(VENV) || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e .
	touch $(STAMP)

study: $(STAMP)
	$(BIN)/waitr study --random 3 --seed 0 --workers 2 --max-iterations 40 --out runs/study

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/waitr bench

clean:
	rm -rf $(VENV) build *.egg-info
