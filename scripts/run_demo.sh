#!/usr/bin/env bash
# scripts/run_demo.sh [DEMO ARGS...] -- set up (idempotent), then run `uavjam demo`
# under scripts/env.sh (DDS on loopback only).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

bash scripts/setup.sh

# shellcheck source=scripts/env.sh
source scripts/env.sh
exec "$ROOT/.venv/bin/uavjam" demo "$@"
