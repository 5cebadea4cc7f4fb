# Two commands do everything on a fresh machine:  make demo   and   make test
# The virtual environment is (re)built only when pyproject.toml or this Makefile change.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# Installed before the project so that its torch range is already met: on this workplace's CPU
# machines the pin resolves to the CPU build on disk; elsewhere PyPI's Linux wheel (CUDA) serves it.
TORCH  := torch==2.13.0

.PHONY: demo test setup clean

demo: $(STAMP)
	$(VENV)/bin/growsplat demo

# One worker process per core, up to four (tests/conftest.py keeps the tests of one expensive
# fixture together): the heavy tests run side by side on a two-core CI machine.
test: $(STAMP)
	$(PY) -m pytest -q -n auto --maxprocesses 4 --dist loadgroup

setup: $(STAMP)

$(STAMP): pyproject.toml Makefile tools/system_deps.sh
	@bash tools/system_deps.sh
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@$(PY) -m pip install -q --upgrade pip
	@$(PY) -m pip install -q "$(TORCH)"
	@$(PY) -m pip install -q -e '.[dev]'
	@touch $(STAMP)

clean:
	rm -rf $(VENV) *.egg-info
