# Set-up is part of every target: a fresh Debian machine needs only `make demo` or `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.cgb-installed
APT_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri
# Headless Chromium lets the test suite open the HTML report like a reader would.
TEST_APT_PACKAGES := chromium
EXTRAS := test,openai,hf,ray

.PHONY: demo test lint system test-system venv clean

demo: venv
	$(PY) -m cgb demo

test: venv test-system
	$(PY) -m pytest -q

lint: venv
	$(VENV)/bin/ruff check src tests benchmarks

system:
	@bash scripts/system_deps.sh $(APT_PACKAGES)

test-system:
	@bash scripts/system_deps.sh --optional $(TEST_APT_PACKAGES)

venv: system $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# The CPU build of torch lies on these machines' disk; pinning it keeps pip from pulling a CUDA build.
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[$(EXTRAS)]"
	touch $(STAMP)

clean:
	rm -rf $(VENV) out
