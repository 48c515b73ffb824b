#!/usr/bin/env bash
# Creates ./.venv (Python >= 3.12) and installs lerobot-juicer with its test extra. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${JUICER_PYTHON:-}
if [ -z "$PY" ]; then
  for cand in python3.12 python3.13; do
    if PYENV_VERSION=3.12.1 command -v "$cand" >/dev/null 2>&1 && PYENV_VERSION=3.12.1 "$cand" -c 'import sys; assert sys.version_info >= (3, 12)' 2>/dev/null; then
      PY="$cand"; break
    fi
  done
fi
[ -n "$PY" ] || { echo "setup.sh: no Python >= 3.12 found; set JUICER_PYTHON=/path/to/python3.12" >&2; exit 1; }
if [ ! -x .venv/bin/python ]; then
  PYENV_VERSION=3.12.1 "$PY" -m venv .venv
fi
stamp=.venv/.juicer-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -e ".[dev]"
  touch "$stamp"
fi
