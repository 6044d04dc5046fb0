# Two entry points for a newcomer: `make demo` runs the main job, `make test` the tests.
# Each creates the virtual environment from pyproject.toml when it is missing or stale.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/rtamp run pour

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(PY) -m pytest

bench: $(STAMP)
	$(VENV)/bin/rtamp bench bus

clean:
	rm -rf $(VENV) build *.egg-info
