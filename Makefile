# The two commands a newcomer needs: `make demo` and `make test`.
# Each creates .venv on first use and installs the project into it.
PYTHON ?= $(shell command -v pyenv >/dev/null 2>&1 && pyenv which python3.12 2>/dev/null || command -v python3.12 || echo python3.12)
VENV := .venv
STAMP := $(VENV)/.installed
OUT ?= out
DEMO ?= close_range_monitor
# Offline, package://drake_models (the iiwa 14 and UR3e scenarios and tests)
# comes from the shared copy beside the checkout when there is one
# (systems/common/model_paths.py applies the variable); set it yourself to
# use another copy, or unset it to let Drake download the package.
CLOSERANGE_DRAKE_MODELS ?= $(firstword $(wildcard $(CURDIR)/../shared/data/drake_models))
export CLOSERANGE_DRAKE_MODELS

.PHONY: demo test lint bench warmup clean

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip

# Installs the project, then compiles its numba kernels once (closerange
# warmup; cached next to the sources), so the first run is not a silent
# compile.
$(STAMP): $(VENV)/bin/python pyproject.toml
	$(VENV)/bin/python -m pip install --quiet -e ".[test]"
	$(VENV)/bin/closerange warmup
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/closerange run $(DEMO) --out $(OUT)/$(DEMO)

test: $(STAMP)
	$(VENV)/bin/python -m pytest -q

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

warmup: $(STAMP)
	$(VENV)/bin/closerange warmup

# The benchmarks' optional peers (Open3D's TSDF integration) on top.
BENCH_STAMP := $(VENV)/.installed-bench
$(BENCH_STAMP): $(STAMP)
	$(VENV)/bin/python -m pip install --quiet -e ".[test,bench]"
	touch $(BENCH_STAMP)

bench: $(BENCH_STAMP)
	$(VENV)/bin/python -m closerange.analysis.bench --out $(OUT)/bench.json

# Reruns the benchmarks, studies and scenarios behind every table and figure
# in docs/ and the README (analysis/evidence.py; minutes to an hour).
.PHONY: evidence
evidence: bench
	$(VENV)/bin/python -m closerange.analysis.evidence --bench $(OUT)/bench.json

clean:
	rm -rf $(OUT) .pytest_cache
