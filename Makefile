# Quickstart: `make demo` runs the main job, `make test` runs the test suite.
# Each creates .venv and installs the package (with the pinned CPU torch) on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl

.PHONY: demo glide-demo test test-slow bench lint install clean

$(BIN)/alhat: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -c constraints.txt torch==2.13.0
	$(BIN)/pip install --quiet -c constraints.txt -e '.[train,test,distributed]'
	# compile the flight model's C callback now (else on first use; without a compiler the
	# Python callback runs, and this line says why)
	$(BIN)/python -c "from alhat_mj.physics import native; ok, why = native.available(); print('compiled flight callback:', native.build() if ok else 'unavailable (' + why + ')')"
	touch $(BIN)/alhat

install: $(BIN)/alhat

demo: install
	$(BIN)/alhat demo

glide-demo: install
	$(BIN)/alhat glide-demo

test: install
	$(BIN)/python -m pytest -q

test-slow: install
	$(BIN)/python -m pytest -q -m slow

bench: install
	$(BIN)/alhat bench

lint: install
	$(BIN)/ruff check alhat_mj tests

clean:
	rm -rf $(VENV) build *.egg-info
