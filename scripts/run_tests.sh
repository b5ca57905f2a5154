#!/usr/bin/env bash
# Runs the whole suite; pytest's "no tests ran" (exit 5) is a failure, never a pass.
# Ends with the suite's wall time and the peak resident set of its test processes (scripts/suite_resources.py);
# the per-process figures are in test-artifacts/resources.json.
set -uo pipefail
cd "$(dirname "$0")/.."
mkdir -p test-artifacts
export HAULWISE_TEST_POSTGRES_URL="${HAULWISE_TEST_POSTGRES_URL:-postgresql+psycopg://postgres@127.0.0.1:5432/postgres}"
export HAULWISE_TEST_RESOURCES="$PWD/test-artifacts/resources.json"
rm -f "$HAULWISE_TEST_RESOURCES"
.venv/bin/python scripts/suite_resources.py -- .venv/bin/python -m pytest "$@"
rc=$?
if [ "$rc" -eq 5 ]; then echo "pytest collected no tests: failing"; exit 1; fi
exit "$rc"
