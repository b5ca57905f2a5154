#!/usr/bin/env bash
# Runs every benchmark under bench/ (each prints its own figures and baseline ratios).
set -uo pipefail
cd "$(dirname "$0")/.."
for b in bench/*/run.py; do
  echo "=== $b"
  .venv/bin/python "$b" || echo "!!! $b failed"
done
