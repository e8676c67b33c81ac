# cdpr_fk: `make track` runs the main job, `make test` the test suite.
# Both create the virtual environment .venv when it is missing or older than its inputs; `make
# track` (and `make kernels`) also build the compiled kernels (LM, UFKNN) of the default run once, ahead of
# it, and again when the code or the configs they are traced from change.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
KSTAMP := $(VENV)/.kernels
KSOURCES := $(shell find cdpr_fk/model cdpr_fk/solvers cdpr_fk/core -name '*.py') $(wildcard conf/*.yaml conf/*/*.yaml)
ARGS ?=

.PHONY: test track kernels benchmark lint clean-venv

$(STAMP): pyproject.toml constraints.txt
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -c constraints.txt -e ".[dev]"
	@touch $(STAMP)

$(KSTAMP): $(STAMP) $(KSOURCES)
	$(PY) scripts/build_kernels.py || echo "make: kernels not built; the solvers run their eager code"
	@touch $(KSTAMP)

kernels: $(KSTAMP)

test: $(STAMP)
	$(PY) -m pytest -n auto --dist loadgroup

track: $(STAMP) $(KSTAMP)
	$(if $(strip $(ARGS)),$(PY) scripts/build_kernels.py $(ARGS) || echo "make: kernels of these overrides not built ahead",)
	$(PY) scripts/track.py $(ARGS)

benchmark: $(STAMP) $(KSTAMP)
	$(PY) scripts/benchmark.py $(ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean-venv:
	rm -rf $(VENV)
