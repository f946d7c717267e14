# mcal — two commands on a fresh machine with Python 3.11 and make:
#   make demo   set up .venv, install mcal, run the bundled demo campaign and the paper reproduction
#   make test   set up .venv with the test extras and run the test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
MCAL   := $(BIN)/mcal

.PHONY: demo test test-slow bench lint clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# Re-install whenever pyproject.toml changes.
$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $@

demo: $(VENV)/.installed
	$(MCAL) run configs/demo.yaml --no-report
	$(MCAL) reproduce xu2019
	@echo
	@echo "Outputs: reports/demo (campaign), reports/xu2019 (paper reproduction)"

test: $(VENV)/.installed
	$(BIN)/python -m pytest

test-slow: $(VENV)/.installed
	$(BIN)/python -m pytest -m slow

bench: $(VENV)/.installed
	$(MCAL) bench

lint: $(VENV)/.installed
	$(BIN)/python -m pip install --quiet ruff
	$(BIN)/ruff check mcal tests
	$(BIN)/ruff format --check mcal tests

clean:
	rm -rf $(VENV) reports/demo reports/xu2019 .pytest_cache
