# The two commands of the README:  make study  |  make test
# Everything else is a building block of those two.
SHELL := /bin/bash
VENV ?= .venv
CORES ?= 2
SNAKEMAKE := $(VENV)/bin/snakemake
export PATH := $(abspath $(VENV))/bin:$(PATH)
export OMPI_ALLOW_RUN_AS_ROOT := 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM := 1

.PHONY: setup study test test-other lint dry-run clean help

help:
	@echo "make study        set up (Debian packages, .venv) and run the default study (config/config.yaml)"
	@echo "make test         set up and run the test suite"
	@echo "make lint         ruff check of src, tests and benchmarks (part of make test)"
	@echo "make test-other   run the test suite in a root filesystem of the other Debian release"
	@echo "make dry-run      list the jobs of the default study"

setup:
	@VENV=$(VENV) scripts/setup.sh

study: setup
	$(SNAKEMAKE) --profile workflow/profiles/default --cores $(CORES) $(SNAKEMAKE_ARGS)

dry-run: setup
	$(SNAKEMAKE) --profile workflow/profiles/default --cores $(CORES) -n $(SNAKEMAKE_ARGS)

test: setup lint
	$(VENV)/bin/python -m pytest $(PYTEST_ARGS)

lint: setup
	$(VENV)/bin/ruff check src tests benchmarks

test-other:
	scripts/other-release.sh test

clean:
	rm -rf results .snakemake
