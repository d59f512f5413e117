SHELL := /bin/bash
PY ?= python

.PHONY: install test test-ci test-all lint format type commit-checks docs

install:  ## set up a fresh checkout (virtual environment in .venv)
	python3 -m venv .venv && . .venv/bin/activate && pip install -q --upgrade pip \
	  && pip install -q -c constraints.txt torch==2.13.0 && pip install -q -c constraints.txt -e ".[dev,box2d]" \
	  && pip install -q -c constraints.txt --no-deps --target .venv/gym-0.26 gym gym-notices  # SB3 1.x files' test only

test:  ## the tests a newcomer runs (slow and ci tests deselected), two workers side by side
	$(PY) -m pytest -q -n 2 --dist loadgroup

test-ci:  ## the long tests CI runs after `make test` (marked ci)
	$(PY) -m pytest -q -n 2 --dist loadgroup -m ci

test-all:  ## every test, the slow ones too
	$(PY) -m pytest -q -n 2 --dist loadgroup -m ""

lint:
	$(PY) -m ruff check sb3_tedqn tests examples benchmarks docs/conf.py docs/figures

format:
	$(PY) -m ruff format sb3_tedqn tests examples benchmarks docs/figures

type:
	$(PY) -m mypy sb3_tedqn

commit-checks: format type lint

docs:  ## the documentation site (Sphinx, warnings as errors) in docs/_build/html
	$(PY) -m sphinx -W --keep-going -q -b html docs docs/_build/html
