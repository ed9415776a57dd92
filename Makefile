PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench clean

# the Makefile too: a change to what is installed here reaches existing venvs; the C code is
# compiled by the install; the bytecode too, as a regular install makes it (where
# PYTHONDONTWRITEBYTECODE is set, as on the machines here, every command would compile the sources
# again: about 30 ms a process)
$(STAMP): pyproject.toml Makefile $(wildcard detector/*.c detector/*.h detector/*/*.c)
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test,dask,photos]'
	$(BIN)/python -m compileall -q tangle_viz detector
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/tangle-viz demo

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/tangle-viz bench

clean:
	rm -rf $(VENV) build *.egg-info
