#!/usr/bin/env bash
# The tests: set up, then run the fast test suite (add -m slow or "" to run the slow ones as well).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh
exec .venv/bin/python -m pytest -q -m "not slow" "$@"
