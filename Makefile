# Two commands do everything on a fresh machine: `make demo` and `make test`.
# Each builds .venv/ from requirements.lock on first use (PyPI only).

PYTHON ?= python3
UV_VERSION := 0.13.14
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PYTEST_WORKERS ?= 2

.PHONY: all test demo venv lock clean

all: test

$(STAMP): requirements.lock pyproject.toml setup.py
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check "uv==$(UV_VERSION)"
	$(BIN)/uv pip install --quiet --compile-bytecode --python $(BIN)/python -r requirements.lock
	$(BIN)/uv pip install --quiet --python $(BIN)/python --no-deps -e .
	touch $(STAMP)

venv: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -n $(PYTEST_WORKERS) -q

demo: $(STAMP)
	$(BIN)/python scripts/demo.py --out out/demo

# Re-pin after changing dependencies in pyproject.toml.
lock: $(STAMP)
	$(BIN)/uv pip compile pyproject.toml --extra test --extra ray --python-version 3.11 -o requirements.lock

clean:
	rm -rf $(VENV) out
