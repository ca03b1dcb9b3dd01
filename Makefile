# Two entry points for a fresh machine with Python 3.11+ and make:
#   make demo   set up .venv with what the demo needs, open the app on the default layout,
#               then install the rest (figures, sweeps, the web server, the tests)
#   make test   set up .venv with everything, then run the whole test suite
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
# Two stamps, two stages: the demo's own dependencies first, everything else after.
DEMO_STAMP := $(VENV)/.installed-demo
STAMP      := $(VENV)/.installed
# uv resolves and downloads in parallel: a fresh clone reaches the demo in about half pip's time.
# It is used from PATH where present, else installed from PyPI into the venv; UV=0 (or a failed
# install of uv) leaves everything to pip.
UV ?= 1
ifeq ($(UV),0)
INSTALL = $(BIN)/python -m pip install --quiet
else
INSTALL = sh -c 'if [ -x "$(BIN)/uv" ]; then exec "$(BIN)/uv" pip install --quiet --python "$(BIN)/python" --reinstall-package confidence-handover "$$@"; \
	else exec "$(BIN)/python" -m pip install --quiet "$$@"; fi' install
endif

.PHONY: demo test lint test-textual-lowest bench venv clean lock serve

venv: $(STAMP)

$(BIN)/python:
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "Python 3.11+ is required")'
	$(PYTHON) -m venv $(VENV)
ifneq ($(UV),0)
	@if command -v uv >/dev/null 2>&1; then ln -sf "$$(command -v uv)" $(BIN)/uv; \
	else $(BIN)/python -m pip install --quiet uv || echo "uv could not be installed: installing with pip"; fi
endif

# constraints.txt holds the versions the test suite (its terminal snapshots
# above all) was made with; `make lock` refreshes it from the newest releases.
$(DEMO_STAMP): pyproject.toml constraints.txt | $(BIN)/python
	$(INSTALL) -c constraints.txt -e .
	@touch $(DEMO_STAMP)

$(STAMP): $(DEMO_STAMP)
	$(INSTALL) -c constraints.txt -e '.[dev]'
	@touch $(STAMP)

# The extras install after the demo closes (once): the first frame waits only for what it draws.
demo: $(DEMO_STAMP)
	$(BIN)/handover demo
	@test -f $(STAMP) || { echo "installing the extras and the test tools into $(VENV) (once; Ctrl+C skips)"; \
		$(MAKE) --no-print-directory venv; }

# One test process per core and one more (pytest-xdist): many tests wait on a real clock or on a child
# process starting, and the extra worker computes meanwhile (on 2 cores the tests took 4 min 56 s with 3
# workers, 8 min with 2 in a fresh clone's make test, at a similar load). TEST_WORKERS=auto: one per core.
TEST_WORKERS ?= $(shell $(PYTHON) -c 'import os; print((os.cpu_count() or 1) + 1)')
# ruff first (a fraction of a second); mypy beside the tests: from a fresh clone it has no cache yet
# and takes about half a minute of one core, which the suite would otherwise wait for.
# The suite starts a hundred or so Python processes (xdist workers, the commands it runs for real):
# they share one bytecode cache under $(VENV)/pycache, also where PYTHONDONTWRITEBYTECODE is set,
# so only the first of them compiles Textual, numba and scipy from source (about 3 s of CPU each).
test: export PYTHONPYCACHEPREFIX := $(abspath $(VENV))/pycache
test: $(STAMP)
	$(BIN)/ruff check core tui tests benchmarks
	@unset PYTHONDONTWRITEBYTECODE; \
	$(BIN)/mypy > $(VENV)/mypy.out 2>&1 & mypy=$$!; \
	$(BIN)/python -m pytest -n $(TEST_WORKERS); tests=$$?; \
	wait $$mypy; typed=$$?; cat $(VENV)/mypy.out; \
	exit $$(( tests != 0 ? tests : typed ))

# ruff and mypy with their settings in pyproject.toml (mypy keeps its cache in .mypy_cache).
lint: $(STAMP)
	$(BIN)/ruff check core tui tests benchmarks
	$(BIN)/mypy

# pyproject.toml's lower bound of Textual is the lowest release the suite passes with: this installs it into a
# venv of its own and runs against it the demo's tests and the tests of the three modules that read Textual's
# private parts: the drawing shortcuts (cell by cell), the footer, the terminal driver's stamps.
LOWEST := $(VENV)-textual-lowest
test-textual-lowest: $(STAMP)
	@test -x $(LOWEST)/bin/python || $(PYTHON) -m venv $(LOWEST)
	grep -v -i '^textual==' constraints.txt > $(LOWEST)/constraints.txt
	low=$$(sed -n 's/^ *"textual>=\([0-9.]*\),.*/\1/p' pyproject.toml); echo "Textual $$low"; \
	if [ -x "$(BIN)/uv" ]; then \
		$(BIN)/uv pip install --quiet --python $(LOWEST)/bin/python -c $(LOWEST)/constraints.txt -e '.[dev]' "textual==$$low"; \
	else $(LOWEST)/bin/python -m pip install --quiet -c $(LOWEST)/constraints.txt -e '.[dev]' "textual==$$low"; fi
	$(LOWEST)/bin/python -m pytest -n auto -p no:cacheprovider tests/tui/test_demo.py tests/tui/test_frame_lines.py \
		tests/tui/test_footer.py tests/tui/test_terminal_timing.py

# The demo in a web browser at http://127.0.0.1:8000 (no authentication: this machine only).
serve: $(STAMP)
	$(BIN)/handover serve

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

lock:
	rm -rf .lock-venv
	$(PYTHON) -m venv .lock-venv
	.lock-venv/bin/python -m pip install --quiet --upgrade pip
	.lock-venv/bin/python -m pip install --quiet -e '.[dev]'
	.lock-venv/bin/python -m pip freeze --exclude-editable | grep -v -i -E "^(confidence-handover|uv)==" > constraints.txt
	rm -rf .lock-venv
	@echo "constraints.txt refreshed: run make test (snapshots may need --snapshot-update) and commit it"

clean:
	rm -rf $(VENV) $(LOWEST) .pytest_cache
