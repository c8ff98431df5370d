# Two entry points, each creating the virtual environment it needs:
#   make demo   run the mother-ship scenario, writing runs/mother_ship/ (log, summary, plots)
#   make test   run the whole test suite
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	$(PY) -m pip install --quiet --no-deps 'MAVProxy>=1.8.70'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/shoal run scenarios/mother_ship.toml --out runs/mother_ship --plots

test: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) benchmarks/bench_batch.py

clean:
	rm -rf $(VENV) runs .pytest_cache
