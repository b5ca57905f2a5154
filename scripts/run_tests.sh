#!/usr/bin/env bash
# Runs the whole suite; pytest's "no tests ran" (exit 5) is a failure, never a pass.
set -uo pipefail
cd "$(dirname "$0")/.."
mkdir -p test-artifacts
export HAULWISE_TEST_POSTGRES_URL="${HAULWISE_TEST_POSTGRES_URL:-postgresql+psycopg://postgres@127.0.0.1:5432/postgres}"
.venv/bin/python -m pytest "$@"
rc=$?
if [ "$rc" -eq 5 ]; then echo "pytest collected no tests: failing"; exit 1; fi
exit "$rc"
