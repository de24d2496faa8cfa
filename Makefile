# ROSER course book: build, test, open.   `make help` lists the targets.
#
# `make book` and `make test` are the only set-up commands a fresh machine needs: both first make
# sure .venv matches requirements.txt + pyproject.toml (a stamp file named by their sha256), then do
# their job. Every command they run is printed; `make -n <target>` shows them without running.

SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := help
.DELETE_ON_ERROR:
MAKEFLAGS += --no-builtin-rules --no-print-directory

PYTHON   ?= python3
VENV     ?= .venv
BIN      := $(abspath $(VENV))/bin
PY       := $(BIN)/python
PIP      := $(PY) -m pip
JB       := $(BIN)/jupyter-book
JUPYTEXT := $(BIN)/jupytext

# torch is installed first and alone, with the exact pin requirements.txt holds: that resolves to the
# CPU wheel where one is on disk; an unpinned torch pulls a multi-GB CUDA build.
TORCH_SPEC ?= $(shell grep -E '^torch==' requirements.txt 2>/dev/null)
# e.g. TORCH_PIP_ARGS="--index-url https://download.pytorch.org/whl/cpu" for PyTorch's CPU-only wheels
TORCH_PIP_ARGS ?=
# jupyterlab is not in requirements.txt (the book and the tests do not need it): `make lab`
# installs this pin on demand.
JUPYTERLAB_SPEC ?= jupyterlab==4.6.7

# The venv is current when its stamp carries the sha256 of requirements.txt + pyproject.toml.
REQ_HASH   := $(shell cat requirements.txt pyproject.toml 2>/dev/null | sha256sum | cut -c1-16)
VENV_STAMP := $(VENV)/.roser-env-$(REQ_HASH)
# ... and its python still runs (a deleted or broken interpreter forces a rebuild despite the stamp).
VENV_OK    := $(shell $(PY) -c "" >/dev/null 2>&1 && echo ok)

# A clean build: every page rebuilt (--all, cache cleared first), warnings (a failing cell
# included) are errors, and all of them are reported before the build fails.
JB_FLAGS := --all -W -n --keep-going
BOOK_MODE ?= book

# Builds and tests never render MuJoCo scenes; tqdm.auto bars would become widgets (tqdm ignores
# TQDM_DISABLE when disable= is passed explicitly, as tqdm.notebook always does: roser_lib must honour it).
export MUJOCO_GL := disable
export TQDM_DISABLE := 1
# Subprocesses (the notebook kernels, jupytext, the CLI tests) use the venv's tools.
export PATH := $(BIN):$(PATH)

say = @printf '\n==> %s\n' $(1)

.PHONY: FORCE help venv book book-cached student test test-unit test-nbval test-book test-built test-student browser-check lab clean distclean

help:
	@echo "ROSER course book -- targets (each prints what it runs):"
	@echo "  make book     create/refresh .venv, execute every chapter (ROSER_MODE=book), build _build/html"
	@echo "  make test     create/refresh .venv, then: pytest tests; every chapter under nbval (smoke);"
	@echo "                a clean smoke-mode book build (_build/smoke/_build/html) and its offline check;"
	@echo "                the student edition in smoke mode, searched for solution text"
	@echo "  make lab      JupyterLab + jupytext: notebooks/*.md open as notebooks"
	@echo "  make student  student edition: no solutions, sources or instructor guide (_build/student/_build/html)"
	@echo "  make browser-check  headless Chromium opens every page of a built book (BROWSER_BOOK=$(BROWSER_BOOK))"
	@echo "  make book-cached  incremental book build reusing the execution cache (authoring only)"
	@echo "  make clean    remove _build and caches (keeps .venv);  make distclean  also removes .venv"
	@echo "  make venv     only create/refresh .venv"

# ---------------------------------------------------------------- virtual environment
venv: $(VENV_STAMP)

$(VENV_STAMP): $(if $(VENV_OK),,FORCE)
	$(call say,"$(VENV) missing or stale (requirements.txt + pyproject.toml sha256 $(REQ_HASH)): installing")
	@test -n "$(TORCH_SPEC)" || { echo "requirements.txt has no 'torch==' pin" >&2; exit 1; }
	$(PY) -c "" 2>/dev/null || $(PYTHON) -m venv --clear $(VENV)
	$(call say,"torch first and alone: $(TORCH_SPEC)")
	$(PIP) install "$(TORCH_SPEC)" $(TORCH_PIP_ARGS)
	$(call say,"pinned set: requirements.txt")
	$(PIP) install -r requirements.txt
	$(call say,"roser_lib itself: editable and without dependencies")
	$(PIP) install --no-deps -e .
	rm -f $(VENV)/.roser-env-*
	echo "$(REQ_HASH)" > $@

FORCE:

# ---------------------------------------------------------------- the book
book: venv
	$(call say,"clean book build: clearing _build/html + its doctrees + the execution cache")
	rm -rf _build/html _build/.doctrees _build/.jupyter_cache _build/jupyter_execute
	$(call say,"executing every chapter (ROSER_MODE=$(BOOK_MODE)) in parallel (a process per core) into the execution cache")
	ROSER_MODE=$(BOOK_MODE) $(PY) scripts/execute_chapters.py --cache _build/.jupyter_cache
	$(call say,"building the HTML (pages come from the cache; a page it misses is executed here)")
	ROSER_MODE=$(BOOK_MODE) $(JB) build $(JB_FLAGS) .
	$(call say,"book: $(CURDIR)/_build/html/index.html (execution reports: _build/html/reports/)")

# Authoring only: re-executes just the chapters whose code changed. The cache does not notice
# changes in roser_lib or in installed packages; `make book` is the real build.
book-cached: venv
	ROSER_MODE=$(BOOK_MODE) $(JB) build -W -n --keep-going .

# The student edition: _config_student.yml hides the solutions and ships no page source (no
# _sources/, no download button); its toc is _toc.yml without the instructor guide.
STUDENT_TOC := _build/student_toc.yml

student: venv
	$(call say,"student edition (solutions hidden): clean build with _config_student.yml")
	rm -rf _build/student
	mkdir -p _build
	$(PY) scripts/student_toc.py _toc.yml $(STUDENT_TOC)
	ROSER_MODE=$(BOOK_MODE) $(PY) scripts/execute_chapters.py --toc $(STUDENT_TOC) --cache _build/student/_build/.jupyter_cache
	ROSER_MODE=$(BOOK_MODE) $(JB) build $(JB_FLAGS) --config _config_student.yml --toc $(STUDENT_TOC) --path-output _build/student .
	$(call say,"student edition: $(CURDIR)/_build/student/_build/html/index.html")

# ---------------------------------------------------------------- tests
# pytest's exit code 5 (no tests collected) is a failure like any other non-zero code.
test: venv
	$(MAKE) test-unit
	$(MAKE) test-nbval
	$(MAKE) test-book
	$(MAKE) test-built
	$(MAKE) test-student
	$(call say,"make test: all passed")

test-unit: venv
	$(call say,"unit and CLI smoke tests: pytest tests (ROSER_MODE=smoke)")
	ROSER_MODE=smoke $(PY) -m pytest tests --ignore=tests/test_sweep.py
	$(call say,"study sweeps in a pytest process of their own (submitit's process pool and log handlers)")
	ROSER_MODE=smoke $(PY) -m pytest tests/test_sweep.py

test-nbval: venv
	$(call say,"converting notebooks/*.md to _build/nbval/*.ipynb (jupytext)")
	rm -rf _build/nbval
	mkdir -p _build/nbval
	@ls notebooks/*.md >/dev/null || { echo "no chapters in notebooks/" >&2; exit 1; }
	for f in notebooks/*.md; do $(JUPYTEXT) --to ipynb --output "_build/nbval/$$(basename "$${f%.md}").ipynb" "$$f"; done
	$(call say,"executing every chapter under nbval (ROSER_MODE=smoke)")
	ROSER_MODE=smoke $(PY) -m pytest -p no:cacheprovider --nbval-lax --nbval-current-env --nbval-cell-timeout=600 _build/nbval

test-book: venv
	$(call say,"clean smoke-mode book build (ROSER_MODE=smoke): _build/smoke/_build/html")
	rm -rf _build/smoke
	ROSER_MODE=smoke $(PY) scripts/execute_chapters.py --cache _build/smoke/_build/.jupyter_cache
	ROSER_MODE=smoke $(JB) build $(JB_FLAGS) --path-output _build/smoke .

# Tests of a built tree: the smoke book loads nothing from the network (run after test-book).
test-built: venv
	$(call say,"offline check of the built smoke book: tests/test_offline.py on _build/smoke/_build/html")
	ROSER_BUILT_HTML=_build/smoke/_build/html ROSER_MODE=smoke $(PY) -m pytest -p no:cacheprovider tests/test_offline.py

# The student edition in smoke mode, grepped for every solution's text. It reuses the execution
# cache of the smoke book that test-book has just built from the same sources (when present), so
# the chapters are not executed twice; without it they are executed here.
test-student: venv
	$(call say,"student edition in smoke mode: _build/student-smoke/_build/html")
	rm -rf _build/student-smoke
	mkdir -p _build/student-smoke/_build
	if [ -d _build/smoke/_build/.jupyter_cache ]; then cp -r _build/smoke/_build/.jupyter_cache _build/student-smoke/_build/; fi
	$(PY) scripts/student_toc.py _toc.yml $(STUDENT_TOC)
	ROSER_MODE=smoke $(JB) build $(JB_FLAGS) --config _config_student.yml --toc $(STUDENT_TOC) --path-output _build/student-smoke .
	$(call say,"no solution text or page source or remote load in the student edition")
	ROSER_STUDENT_HTML=_build/student-smoke/_build/html ROSER_BUILT_HTML=_build/student-smoke/_build/html ROSER_FULL_HTML=_build/smoke/_build/html \
	  ROSER_MODE=smoke $(PY) -m pytest -p no:cacheprovider tests/test_student_edition.py tests/test_offline.py

# ---------------------------------------------------------------- browser check (not part of CI)
# Headless Chromium opens every page of a built book: screenshots under _build/screenshots/, fails on
# console errors, unrendered math, broken images and error outputs. BROWSER_BOOK picks the tree.
BROWSER_BOOK ?= _build/html
APT := $(if $(filter 0,$(shell id -u)),,sudo )apt-get

browser-check: venv
	@test -f $(BROWSER_BOOK)/index.html || { echo "no built book in $(BROWSER_BOOK): run make book (or BROWSER_BOOK=_build/smoke/_build/html after make test-book)" >&2; exit 1; }
	@if ! command -v chromium >/dev/null 2>&1; then \
	  printf '\n==> %s\n' "chromium is not installed: installing Debian's package (needs apt and root or sudo)"; \
	  echo "$(APT) update && $(APT) install -y chromium"; \
	  $(APT) update && $(APT) install -y chromium; \
	fi
	$(call say,"headless Chromium on every page of $(BROWSER_BOOK)")
	$(PY) scripts/browser_check.py $(BROWSER_BOOK) --screenshots _build/screenshots

# ---------------------------------------------------------------- Jupyter
# Double-clicking a chapter opens it as a notebook: the override below sets jupytext's notebook
# view as the default viewer for Markdown/MyST, for this venv only.
LAB_OVERRIDES := $(VENV)/share/jupyter/lab/settings/overrides.json
# Extra arguments for `jupyter lab`, e.g. make lab LAB_ARGS="--no-browser --port=8890"
LAB_ARGS ?=
# Containers often run as root, which Jupyter refuses without this flag.
LAB_ROOT := $(if $(filter 0,$(shell id -u)),--allow-root)

lab: venv
	@if ! $(PY) -c "import jupyterlab" 2>/dev/null; then \
	  printf '\n==> %s\n' "jupyterlab is not in requirements.txt (the book build and the tests do not need it)."; \
	  printf '==> %s\n' "Installing $(JUPYTERLAB_SPEC) into $(VENV) once, keeping every installed package at its version:"; \
	  mkdir -p _build; \
	  echo "$(PIP) freeze --exclude-editable > _build/lab-constraints.txt"; \
	  $(PIP) freeze --exclude-editable > _build/lab-constraints.txt; \
	  echo "$(PIP) install $(JUPYTERLAB_SPEC) -c _build/lab-constraints.txt"; \
	  $(PIP) install "$(JUPYTERLAB_SPEC)" -c _build/lab-constraints.txt; \
	fi
	@if [ ! -f $(LAB_OVERRIDES) ]; then \
	  echo "writing $(LAB_OVERRIDES): Markdown/MyST files open as Jupytext notebooks"; \
	  mkdir -p $(dir $(LAB_OVERRIDES)); \
	  printf '%s\n' '{"@jupyterlab/docmanager-extension:plugin": {"defaultViewers": {"markdown": "Jupytext Notebook", "myst": "Jupytext Notebook"}}}' > $(LAB_OVERRIDES); \
	fi
	$(call say,"JupyterLab with jupytext: open notebooks/*.md (ROSER_MODE=$${ROSER_MODE:-book}); Ctrl-C stops it")
	$(BIN)/jupyter lab --ServerApp.root_dir=$(CURDIR) --LabApp.default_url=/lab/tree/notebooks $(LAB_ROOT) $(LAB_ARGS)

# ---------------------------------------------------------------- cleaning
clean:
	$(call say,"removing _build + caches + build metadata (.venv is kept)")
	rm -rf _build .pytest_cache *.egg-info build dist
	find . -path ./$(VENV) -prune -o -type d \( -name __pycache__ -o -name .ipynb_checkpoints \) -prune -exec rm -rf {} +

distclean: clean
	$(call say,"removing $(VENV)")
	rm -rf $(VENV)
