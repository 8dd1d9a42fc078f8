# Set-up is part of every target: a fresh Debian machine needs only `make demo` or `make test`.
# `make demo` installs what the demo needs (the core: no torch, transformers, Ray or openai);
# `make test` adds the extras the test suite exercises.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
CORE_STAMP := $(VENV)/.cgb-core
TEST_STAMP := $(VENV)/.cgb-test
APT_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri
# Headless Chromium lets the test suite open the HTML report like a reader would.
TEST_APT_PACKAGES := chromium
# The chat-model client, GroundingDINO/SAM (tiny random models, never downloaded), Ray, Parquet, pandas.
TEST_EXTRAS := test,openai,hf,ray,parquet,pandas
# The CPU build of torch lies on these machines' disk; pinning it keeps pip from pulling a CUDA build.
TORCH := torch==2.13.0

.PHONY: demo test lint system test-system venv venv-test clean

demo: venv
	$(PY) -m cgb demo

test: venv-test test-system
	$(PY) -m pytest -q

lint: venv-test
	$(VENV)/bin/ruff check src tests benchmarks

system:
	@bash scripts/system_deps.sh $(APT_PACKAGES)

test-system:
	@bash scripts/system_deps.sh --optional $(TEST_APT_PACKAGES)

venv: system $(CORE_STAMP)

venv-test: system $(TEST_STAMP)

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip

$(CORE_STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install -q -e .
	touch $@

$(TEST_STAMP): pyproject.toml $(CORE_STAMP)
	$(PY) -m pip install -q $(TORCH)
	$(PY) -m pip install -q -e ".[$(TEST_EXTRAS)]"
	touch $@

clean:
	rm -rf $(VENV) out
