# The two commands of the README:  make study  |  make test
# Everything else is a building block of those two.
SHELL := /bin/bash
VENV ?= .venv
CORES ?= 2
SNAKEMAKE := $(VENV)/bin/snakemake
export PATH := $(abspath $(VENV))/bin:$(PATH)
export OMPI_ALLOW_RUN_AS_ROOT := 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM := 1

.PHONY: setup setup-test setup-slurm study test test-slurm test-other lint mutation dry-run clean help

help:
	@echo "make study        set up (Debian packages, .venv) and run the default study (config/config.yaml)"
	@echo "make test         set up and run the test suite"
	@echo "make lint         ruff check of src, tests and benchmarks (part of make test)"
	@echo "make test-slurm   set up SLURM (Debian packages, executor plugin) and run a study on a one-node cluster"
	@echo "make test-other   run the test suite in a root filesystem of the other Debian release"
	@echo "make mutation     mutation testing of the physics kernels (mutmut; MUTATE='liverstudy.trees.*' for a subset)"
	@echo "make dry-run      list the jobs of the default study"

setup:
	@VENV=$(VENV) scripts/setup.sh

setup-test: setup
	@scripts/debian-packages.sh workflow/envs/test-packages.txt

setup-slurm: setup
	@VENV=$(VENV) scripts/setup-slurm.sh

study: setup
	$(SNAKEMAKE) --profile workflow/profiles/default --cores $(CORES) $(SNAKEMAKE_ARGS)

dry-run: setup
	$(SNAKEMAKE) --profile workflow/profiles/default --cores $(CORES) -n $(SNAKEMAKE_ARGS)

# Tests that start no Snakemake study share the cores (pytest-xdist); the workflow tests then run one at a
# time, each study on all $(CORES) cores.
test: setup-test lint
	$(VENV)/bin/python -m pytest -n $(CORES) -m "not workflow" $(PYTEST_ARGS)
	$(VENV)/bin/python -m pytest -m workflow $(PYTEST_ARGS)

lint: setup
	$(VENV)/bin/ruff check src tests benchmarks

# Not part of make test: about 25 min for the numpy kernels, hours with grow.mechanics and perfuse.forms
# (every mutant of a UFL form is compiled anew). Results: mutants/ (mutmut's cache), results/mutation/score.md.
MUTATE ?=
mutation: setup
	PIP_DISABLE_PIP_VERSION_CHECK=1 $(VENV)/bin/python -m pip install -q -c $(VENV)/debian-constraints.txt -e ".[test,mutation]"
	rm -rf mutants/src/liverstudy/data     # mutmut copies non-Python files only where missing: never stale
	$(VENV)/bin/mutmut run $(MUTATE)
	$(VENV)/bin/python scripts/mutation_report.py

# A real one-node SLURM cluster (munged, MariaDB, slurmdbd, slurmctld, slurmd in a temporary folder)
# and a study through workflow/profiles/slurm: tests/test_slurm.py
test-slurm: setup-slurm
	$(VENV)/bin/python -m pytest --slurm tests/test_slurm.py $(PYTEST_ARGS)

test-other:
	scripts/other-release.sh test

clean:
	rm -rf results .snakemake
