# Two entry points for a fresh machine with Python 3.11+ and make:
#   make demo   set up .venv, then open the app on the default layout
#   make test   set up .venv, then run the whole test suite
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test bench venv clean lock

venv: $(STAMP)

# constraints.txt holds the versions the test suite (its terminal snapshots
# above all) was made with; `make lock` refreshes it from the newest releases.
$(STAMP): pyproject.toml constraints.txt
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "Python 3.11+ is required")'
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[dev]'
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/handover demo

# -n auto: one test process per core (pytest-xdist); the suite takes about half as long on 2 cores.
test: $(STAMP)
	$(BIN)/python -m pytest -n auto

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

lock:
	rm -rf .lock-venv
	$(PYTHON) -m venv .lock-venv
	.lock-venv/bin/python -m pip install --quiet --upgrade pip
	.lock-venv/bin/python -m pip install --quiet -e '.[dev]'
	.lock-venv/bin/python -m pip freeze --exclude-editable | grep -v -i '^confidence-handover' > constraints.txt
	rm -rf .lock-venv
	@echo "constraints.txt refreshed: run make test (snapshots may need --snapshot-update) and commit it"

clean:
	rm -rf $(VENV) .pytest_cache
