# smms — the two commands: `make run` (set up + run the default scenario) and `make test`.
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
OUT    ?= out/default

.PHONY: run test bench bench-certify lint docs reproduce reproduce-quick clean
# pytest-xdist workers of `make test` (2 = this project's 2-core reference machine)
TEST_WORKERS ?= 2

# the installer: uv where it installs (measured on this machine: the test extras in 15 s
# against pip's 51 s, the same versions), else pip. uv compiles the bytecode as pip does:
# this machine sets PYTHONDONTWRITEBYTECODE=1, and without .pyc files every test process
# compiles NumPy, SciPy, Numba, cvxpy... anew (the suite took 421 s instead of ~300 s)
$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet uv || $(PY) -m pip install --quiet --upgrade pip
pip_install = if [ -x $(VENV)/bin/uv ]; then \
  $(VENV)/bin/uv pip install --quiet --compile-bytecode --python $(PY) $(1); \
  else $(PY) -m pip install --quiet $(1); fi
TEST_EXTRAS = test,sweep,live,mujoco,foxglove,ros2

# stamps: reinstall when pyproject.toml changes
$(VENV)/.stamp-run: pyproject.toml | $(VENV)/bin/python
	$(call pip_install,-e ".[sweep]")
	touch $@

$(VENV)/.stamp-test: pyproject.toml | $(VENV)/bin/python
	$(call pip_install,-e ".[$(TEST_EXTRAS)]")
	touch $@ $(VENV)/.stamp-run

run: $(VENV)/.stamp-run
	$(VENV)/bin/smms run --out $(OUT) --force

# the browser tests drive Debian's chromium (Playwright's own browser download cannot work
# offline); installed here when missing and possible (root + apt), else those tests skip
CHROMIUM ?= /usr/bin/chromium
$(CHROMIUM):
	@if command -v apt-get >/dev/null 2>&1 && [ "$$(id -u)" = 0 ]; then \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) \
	  >/dev/null 2>&1 || echo "chromium could not be installed: browser tests will skip"; \
	else echo "chromium missing (needs root + apt): browser tests will skip"; fi

# the suite on TEST_WORKERS processes: each test module is one group (its fixtures, e.g. the
# experiment report, are built once) and the live tests with a real-time loop share one group,
# so that one such run at a time meets its deadlines (lockstep ones run beside the others:
# tests/conftest.py); prints how long it took
test: $(VENV)/.stamp-test | $(CHROMIUM)
	@start=$$(date +%s); $(PY) -m pytest -rsx -q -n $(TEST_WORKERS) --dist loadgroup; rc=$$?; \
	  echo "make test: pytest took $$(( $$(date +%s) - start )) s (exit $$rc)"; exit $$rc

# refresh the README's screenshots: the browser tests write them to build/screenshots/
docs: $(VENV)/.stamp-test | $(CHROMIUM)
	$(PY) -m pytest -rs -q tests/test_console.py tests/test_console_live_browser.py
	mkdir -p docs/img && cp build/screenshots/console-*.png docs/img/

bench: $(VENV)/.stamp-test
	$(PY) benchmarks/run_all.py --write docs/performance.md

bench-certify: $(VENV)/.stamp-test
	$(PY) benchmarks/bench_certify.py

lint: $(VENV)/.stamp-test
	$(PY) -m ruff check src tests benchmarks examples

reproduce: $(VENV)/.stamp-test
	$(VENV)/bin/smms reproduce --out report --force

reproduce-quick: $(VENV)/.stamp-test
	$(VENV)/bin/smms reproduce --quick --out report-quick --force

clean:
	rm -rf out report report-quick sweep-out .pytest_cache
