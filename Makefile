# cdpr_fk: `make track` runs the main job, `make test` the fast tests (`make test-all`: every
# test, the compiled-kernel builds, subprocess and notebook tests too; what CI runs).
# Both create the virtual environment .venv when it is missing or older than its inputs. `make
# track` never waits for a compiler: a solver whose compiled kernel is not on disk runs its eager
# code at once and starts the kernel's build in a low-priority background process, for the next
# run. `make kernels ARGS=...` builds a run's kernels ahead of it (about 30 s each on two cores);
# `make benchmark` does that first, since it measures the warm solvers.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
ARGS ?=

.PHONY: test test-all track kernels benchmark lint clean-venv

$(STAMP): pyproject.toml constraints.txt
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -c constraints.txt -e ".[dev]"
	@touch $(STAMP)

KERNELS = $(PY) scripts/build_kernels.py $(1) || echo "make: kernels not built; the solvers run their eager code"

kernels: $(STAMP)
	$(call KERNELS,$(ARGS))

test: $(STAMP)
	$(PY) -m pytest -n auto --dist loadgroup -m "not slow"

test-all: $(STAMP)
	$(PY) -m pytest -n auto --dist loadgroup

track: $(STAMP)
	$(PY) scripts/track.py $(ARGS)

benchmark: $(STAMP)
	$(call KERNELS,)
	$(PY) scripts/benchmark.py $(ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

clean-venv:
	rm -rf $(VENV)
