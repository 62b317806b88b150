#!/usr/bin/env bash
# Set up (with test tools) and run the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh --dev
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/mypy
.venv/bin/lint-imports  # the import rules of docs/architecture.md (.importlinter)
# one pytest worker per core (at most 4), a test file stays on one worker (its fixtures once)
exec .venv/bin/python -m pytest -n auto --maxprocesses 4 --dist loadfile "$@"
