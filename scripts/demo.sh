#!/usr/bin/env bash
# The main job: set up, then run a seeded demo episode in the default warehouse (pictures + summary in out/demo).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh
exec .venv/bin/lt-demo --seed 0 --out out/demo "$@"
