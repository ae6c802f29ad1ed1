#!/usr/bin/env bash
# Create .venv with a Python >= 3.12 and install fibrejax with its test extras, at the
# versions pinned in constraints.txt (the ranges are in pyproject.toml).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=$(bash scripts/find-python.sh)
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -c constraints.txt -e ".[test]"
echo "fibrejax installed in .venv ($(.venv/bin/python --version))"
