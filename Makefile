# paperkit — see README.md. Every target sets up .venv from environment.lock first.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-lock
NOTEBOOKS := $(sort $(wildcard notebooks/[0-9][0-9]_*.ipynb))
PROFILE ?= paper
export PYTHONHASHSEED := 0
export MPLBACKEND := Agg
# one BLAS thread per process: the study runs one process per core, and the filters' matrices are tiny
# (threads only add overhead); it also keeps BLAS reductions in one fixed order, run after run
export OPENBLAS_NUM_THREADS := 1
export OMP_NUM_THREADS := 1

.PHONY: help env lock generate check-generated test test-lib test-notebooks study atlas report bench mutate clean

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-16s %s\n", $$1, $$2}'

env: $(STAMP)  ## create .venv from environment.lock (a no-op while the lock is unchanged)

$(STAMP): environment.lock pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --require-hashes --no-deps -r environment.lock
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	$(PY) -m ipykernel install --sys-prefix --name python3 > /dev/null
	@$(PY) -c "from paperkit.filters import compiled; print(f'compiled kernels ready in {compiled.warm():.1f} s')"
	@touch $(STAMP)

lock:  ## recompile environment.lock from requirements.in (needs pip-tools)
	@test -x $(VENV)/bin/pip-compile || { test -x $(PY) || $(PYTHON) -m venv $(VENV); $(PY) -m pip install --quiet pip-tools; }
	$(VENV)/bin/pip-compile --generate-hashes --no-emit-index-url --no-emit-find-links --strip-extras \
	  --allow-unsafe --output-file=environment.lock requirements.in

generate: $(STAMP)  ## regenerate paperkit/generated/ from the sympy derivation
	$(PY) -m paperkit generate

check-generated: $(STAMP)  ## fail if paperkit/generated/ is stale
	$(PY) -m paperkit generate --check

# notebooks: one pytest each, stopped at its first failing cell (-x: the cells after it would only fail
# with NameErrors); every notebook runs, and the target fails if any did
define run_notebooks
failed=; for nb in $(NOTEBOOKS); do \
  PAPERKIT_PROFILE=smoke PAPERKIT_OUTPUT=$(1) $(PY) -m pytest -q -x --nbval-lax "$$nb" || failed="$$failed $$nb"; \
done; if [ -n "$$failed" ]; then echo "notebooks that failed:$$failed"; exit 1; fi
endef

# the library tests in one process and the notebooks beside them in another (this machine has 2
# cores; a test process is single-threaded: PAPERKIT_THREADS=1 keeps a compiled run() on many runs on
# one thread, and tests/test_threads.py sets the threads it tests): the notebooks' log is printed when both have ended. The
# notebooks run in a process group of their own (set -m), which the trap stops as a whole on Ctrl-C
# or an error (stopping only the running pytest would let the loop start the next notebook).
# TESTS_BESIDE run in the notebooks' process after the notebooks, to balance the two (from a fresh
# clone the library tests took 160 s beside about 90 s of notebooks; tests/test_study_dask.py takes 35 s,
# tests/test_bench.py, a smoke run of `make bench`, 10 s)
TESTS_BESIDE := tests/test_study_dask.py tests/test_bench.py
test: export PAPERKIT_THREADS := 1
test: $(STAMP)  ## run every test: the library, and beside it the notebooks under nbval (smoke profile)
	@out=$$(mktemp -d); log=$$out/notebooks.log; \
	  set -m; ( ( $(call run_notebooks,$$out) ); nb=$$?; \
	    echo "library tests run after the notebooks: $(TESTS_BESIDE)"; \
	    PAPERKIT_PROFILE=smoke $(PY) -m pytest -q -rs $(TESTS_BESIDE); t=$$?; [ $$nb -eq 0 ] && [ $$t -eq 0 ] ) > $$log 2>&1 & nbjob=$$!; set +m; \
	  trap 'kill -TERM -- -$$nbjob 2>/dev/null && echo "make test: notebooks stopped (their log: $$log)"' EXIT INT TERM; \
	  PAPERKIT_PROFILE=smoke $(PY) -m pytest -q -rs tests $(addprefix --ignore=,$(TESTS_BESIDE)); lib=$$?; \
	  wait $$nbjob; nbrc=$$?; trap - EXIT INT TERM; \
	  echo "notebooks (smoke profile, run beside the library tests; their outputs are in $$out), then $(TESTS_BESIDE)"; cat $$log; \
	  if [ $$lib -ne 0 ] || [ $$nbrc -ne 0 ]; then echo "make test: failed (library tests: exit $$lib, notebooks and $(TESTS_BESIDE): exit $$nbrc)"; exit 1; fi

test-lib: $(STAMP)  ## the library tests alone
	PAPERKIT_PROFILE=smoke $(PY) -m pytest -q -rs tests

test-notebooks: $(STAMP)  ## the notebooks alone, under nbval (smoke profile)
	@out=$$(mktemp -d); echo "notebooks (smoke profile; their outputs go to $$out)"; $(call run_notebooks,$$out)

report: $(STAMP)  ## rebuild every output: run the notebooks in order (PROFILE=paper) with papermill
	@mkdir -p report/notebooks figures
	@for f in report/notebooks/*.ipynb; do [ ! -e "$$f" ] || [ -e "notebooks/$$(basename $$f)" ] || rm -v "$$f"; done
	@start=$$(date +%s); for nb in $(NOTEBOOKS); do \
	  echo "== $$nb"; t0=$$(date +%s); \
	  PAPERKIT_PROFILE=$(PROFILE) $(PY) -m papermill --cwd notebooks -k python3 --no-progress-bar \
	    "$$nb" "report/notebooks/$$(basename $$nb)" || exit 1; \
	  echo "   $$(basename $$nb .ipynb): $$(( $$(date +%s) - t0 )) s"; \
	done; echo "make report: every notebook ran in $$(( $$(date +%s) - start )) s"

study: $(STAMP)  ## run the simulation study alone (PROFILE=paper|smoke; cached, resumable)
	$(PY) -m paperkit study --profile $(PROFILE)

atlas: $(STAMP)  ## the study under every reading of what the paper leaves unstated (PROFILE=paper|smoke; cached)
	$(PY) -m paperkit atlas --profile $(PROFILE)

bench: $(STAMP)  ## speed benchmarks against named baselines (not a test)
	$(PY) benchmarks/run.py $(BENCH_ARGS)

# mutmut is a developer's tool, not a dependency of the tests: it is installed here on demand, pinned,
# into .venv (it brings libcst and a terminal UI, textual and rich, that nothing else uses), not in the lock
MUTMUT := mutmut==3.10.0
PATHS ?= paperkit/filters paperkit/metrics.py paperkit/study.py
mutate: $(STAMP)  ## mutation testing (mutmut) of PATHS= with the fast tests (TESTS= to choose); prints score, survivors
	@$(PY) -m pip show mutmut 2>/dev/null | grep -qx "Version: $(lastword $(subst ==, ,$(MUTMUT)))" || \
	  $(PY) -m pip install --quiet "$(MUTMUT)"
	$(PY) tools/mutate.py $(if $(TESTS),--tests "$(TESTS)") $(PATHS)

clean:  ## remove the environment and caches (keeps committed outputs)
	rm -rf $(VENV) .pytest_cache .cache build *.egg-info
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
