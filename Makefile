# The two commands of the README: `make demo` (main job) and `make test` (tests). Both set up first.
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl
export SDL_VIDEODRIVER ?= dummy
VENV := .venv/bin

.PHONY: setup demo test test-slow lint bench
setup:
	@bash scripts/setup.sh

demo: setup
	$(VENV)/assistron demo

test: setup
	$(VENV)/ruff check src tests benchmarks
	$(VENV)/ruff format --check src tests benchmarks
	$(VENV)/lint-imports
	$(VENV)/mypy
	$(VENV)/python -m pytest

test-slow: setup
	$(VENV)/python -m pytest -m slow

lint: setup
	$(VENV)/ruff check src tests benchmarks
	$(VENV)/ruff format --check src tests benchmarks
	$(VENV)/lint-imports
	$(VENV)/mypy

bench: setup
	$(VENV)/python benchmarks/guidance.py
