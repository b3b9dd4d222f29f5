#!/usr/bin/env bash
# Test command: install what is missing (./setup.sh --no-demo), lint, type-check, then the whole test suite.
set -euo pipefail
cd "$(dirname "$0")"
./setup.sh --no-demo
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/mypy  # the packages, config in pyproject.toml [tool.mypy]
.venv/bin/python -m pytest -q "$@"
