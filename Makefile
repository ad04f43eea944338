# The two set-up commands of the README: `make demo` (main job) and `make test` (tests).
# Both create .venv on first use; nothing is installed outside the repository folder.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean warmup

$(STAMP): setup.py requirements-ros.txt requirements-dev.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements-ros.txt -r requirements-dev.txt -e .
	$(VENV)/bin/gt-twin warmup   # compile the numba kernels once: nodes then start in seconds
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/gt-twin demo --out demo_out

test: $(STAMP)
	$(PY) -m pytest -q test; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 1; fi; exit $$rc

warmup: $(STAMP)   # again after a model change (the cache is keyed on the model sources)
	$(VENV)/bin/gt-twin warmup

lint: $(STAMP)
	$(VENV)/bin/ruff check .

bench: $(STAMP)
	$(PY) bench/run_bench.py

clean:
	rm -rf $(VENV) build install log demo_out
