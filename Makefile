# mcal — two commands on a fresh machine with Python 3.11 and make:
#   make demo   set up .venv, install mcal, run the demo campaign, the paper reproduction,
#               the calibration of five units from raw outputs and
#               the attribution of three units (ends with their PDFs)
#   make test   set up .venv with the test extras and run the test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
MCAL   := $(BIN)/mcal

.PHONY: demo test test-slow bench lint docs clean fonts readme-figure

# System libraries the PDF reports need, installed where they are missing (Debian/apt, root):
# DejaVu Sans (Latin, Greek), WenQuanYi Micro Hei (Chinese), HarfBuzz-subset (fast font
# subsetting in WeasyPrint). Without root or apt, a warning says what to install.
fonts:
	@missing=""; \
	fc-list 2>/dev/null | grep -q "DejaVu Sans" || missing="$$missing fonts-dejavu-core"; \
	fc-list :lang=zh family 2>/dev/null | grep -q . || missing="$$missing fonts-wqy-microhei"; \
	ldconfig -p 2>/dev/null | grep -q libharfbuzz-subset || missing="$$missing libharfbuzz-subset0"; \
	if [ -z "$$missing" ]; then exit 0; fi; \
	if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	  echo "installing for the PDF reports:$$missing"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; \
	else \
	  echo "warning: the PDF reports need:$$missing (apt-get install$$missing)"; \
	fi

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# Re-install whenever pyproject.toml changes.
$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $@

demo: $(VENV)/.installed fonts
	$(MCAL) run configs/demo.yaml
	$(MCAL) reproduce xu2019 -o reports/xu2019
	$(MCAL) infer configs/xu2019-attribution.yaml --measured configs/xu2019-measured.csv
	$(MCAL) calibrate configs/demo.yaml --raw configs/demo-station.csv \
	  --lab customer="ACME Navigation" --lab authorised_by="A. Metrologist, head of laboratory"
	@echo
	@echo "Outputs:"
	@echo "  reports/demo/report.pdf     campaign report (summary.json, samples.parquet beside it)"
	@echo "  reports/xu2019/report.pdf   reproduction of the seed paper's Table 1"
	@echo "  reports/xu2019-attribution/acceptance_SN-{A,B,C}.pdf   acceptance reports"
	@echo "      (accepted, turntable suspected, unit rejected; verdict.json beside them)"
	@echo "  reports/demo-calibration/certificate_ST-0{1,2,3,5}.pdf   calibration certificates"
	@echo "      (PDF/A-3b) from the station's raw outputs, invalid_ST-04.pdf (positions"
	@echo "      exchanged: no certificate), and summary.pdf"

# Pages of the demo report as PNGs for the docs (needs pdftoppm from poppler-utils).
readme-figure: demo
	pdftoppm -r 70 -png -f 1 -l 1 reports/demo/report.pdf docs/img/campaign-report-page
	pdftoppm -r 70 -png -f 3 -l 3 reports/demo/report.pdf docs/img/campaign-report-page

test: $(VENV)/.installed fonts
	$(BIN)/python -m pytest

test-slow: $(VENV)/.installed
	$(BIN)/python -m pytest -m slow

bench: $(VENV)/.installed
	$(MCAL) bench

$(VENV)/.installed-dev: pyproject.toml $(VENV)/.installed
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $@

# The documentation site in site/ (MkDocs, warnings are errors); run by .ci/run.
docs: $(VENV)/.installed-dev
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

# ruff (lint, numpy docstring convention, format), mypy on the package, and the layers of
# .importlinter (lint-imports; docs/development.md "Layers"); run by .ci/run.
lint: $(VENV)/.installed-dev
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/lint-imports

clean:
	rm -rf $(VENV) reports/demo reports/demo-calibration reports/demo-design reports/xu2019 \
	  reports/xu2019-attribution reports/xu2019-units reports/budget-navgrade .pytest_cache site
