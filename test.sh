#!/usr/bin/env bash
# Test command: install what is missing (./setup.sh --no-demo), lint, type-check, then the whole test suite.
#   ./test.sh [pytest args]         everything (the default); the args go to pytest, e.g. -x test/pam_sim
#   ./test.sh --fast [pytest args]  lint, type-check and the quick tests (-m "not graph and not slow"), on the
#                                   venv as it is (the set-up only when there is none)
set -euo pipefail
cd "$(dirname "$0")"
fast=()
if [ "${1:-}" = "--fast" ]; then
  shift
  fast=(-m "not graph and not slow")
fi
if [ ${#fast[@]} -eq 0 ] || [ ! -x .venv/bin/pam-run ]; then
  ./setup.sh --no-demo
fi
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/mypy  # the packages, config in pyproject.toml [tool.mypy]
.venv/bin/python -m pytest -q "${fast[@]}" "$@"
