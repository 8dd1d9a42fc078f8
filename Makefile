# Set-up is part of every target: a fresh Debian machine needs only `make demo` or `make test`.
# `make demo` installs what the demo needs (the core: no torch, transformers, Ray or openai);
# `make test` adds the extras the test suite exercises.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
CORE_STAMP := $(VENV)/.cgb-core
TEST_STAMP := $(VENV)/.cgb-test
APT_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri
# Headless Chromium lets the test suite open the HTML report like a reader would; open3d (a test
# extra: the point-cloud cross-check) loads libusb-1.0.
TEST_APT_PACKAGES := chromium libusb-1.0-0
# The chat-model client, GroundingDINO/SAM (tiny random models, never downloaded), Ray, Parquet, pandas.
TEST_EXTRAS := test,openai,hf,ray,parquet,pandas
# torch's CPU build: a local wheel (pip's find-links; CI machines have one, and stay offline) when
# there is one, else from PyTorch's CPU index, so that pip never pulls the multi-GB CUDA build.
TORCH := torch==2.13.0
TORCH_CPU_INDEX := https://download.pytorch.org/whl/cpu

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
	@if $(PY) -m pip install -q --dry-run --ignore-installed --no-index --no-deps "$(TORCH)" >/dev/null 2>&1; \
	then $(PY) -m pip install -q "$(TORCH)"; \
	else echo "torch: no local wheel; from $(TORCH_CPU_INDEX)"; \
	  $(PY) -m pip install -q "$(TORCH)" --extra-index-url $(TORCH_CPU_INDEX); fi
	$(PY) -m pip install -q -e ".[$(TEST_EXTRAS)]"
	touch $@

clean:
	rm -rf $(VENV) out
