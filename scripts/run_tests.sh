#!/usr/bin/env bash
# scripts/run_tests.sh [PYTEST ARGS...] -- set up (idempotent), then run the test suite
# under scripts/env.sh. Exits non-zero on any failure, including "no tests ran".
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

bash scripts/setup.sh

# shellcheck source=scripts/env.sh
source scripts/env.sh
# A domain of this run's own unless the caller chose one (tests pick their own per test).
export ROS_DOMAIN_ID="${UAVJAM_TEST_DOMAIN_ID:-$((1 + $$ % 101))}"

rc=0
# No path given: pytest.ini's `testpaths = test`; paths given (e.g. test/test_x.py): those.
python -m pytest -p no:cacheprovider --timeout="${UAVJAM_TEST_TIMEOUT:-300}" "$@" || rc=$?
if [[ $rc == 5 ]]; then
    echo "run_tests.sh: ERROR: pytest collected no tests (exit 5); treating as failure" >&2
    exit 1
fi
exit "$rc"
