# Two commands on a fresh machine: `make demo` and `make test`. Each one creates or refreshes .venv.
SHELL := /bin/bash
VENV := .venv
export HF_HUB_OFFLINE ?= 1
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl
export TOKENIZERS_PARALLELISM ?= false

.PHONY: venv demo test lint bench

venv:
	@scripts/venv.sh

demo: venv
	$(VENV)/bin/python -m lerobot_hube.demo

test: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/python -m pytest -q

lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

bench: venv
	$(VENV)/bin/python bench/clik.py
