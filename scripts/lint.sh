#!/usr/bin/env bash
# Lint, format check and type check (set-up included): bash scripts/lint.sh
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
cd "$ROOT"
"$VENV/bin/ruff" check continuum app tests
"$VENV/bin/ruff" format --check continuum app
"$VENV/bin/mypy"
