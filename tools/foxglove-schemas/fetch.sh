#!/usr/bin/env bash
# Fetches the pinned @foxglove/schemas (package-lock.json, integrity-checked by npm ci) from the npm
# registry and writes its JSON schemas to tools/foxglove-schemas/jsonschema/, where
# tools/tests/foxglove_schemas.rs finds them. The fetched files are gitignored.
#
# Exit status: 0 when the schemas are there; 3 when the registry cannot be reached (the test skips,
# saying so, and .ci/run goes on with a warning); anything else is a fault to fix (a lockfile that
# does not install, export.js failing), which .ci/run and the test report as a failure.
set -euo pipefail
cd "$(dirname "$0")"
if [ -f jsonschema/VERSION ] && [ "$(cat jsonschema/VERSION)" = "$(node -p 'require("./package.json").dependencies["@foxglove/schemas"]')" ]; then
  echo "official Foxglove schemas already in $PWD/jsonschema"
  exit 0
fi
rm -rf jsonschema
# Bounded waits, so an unreachable registry is known in about a minute instead of hanging CI.
if ! npm ci --ignore-scripts --no-audit --no-fund --loglevel=error --fetch-retries=1 --fetch-timeout=30000; then
  if ! npm ping --fetch-retries=0 --fetch-timeout=20000 >/dev/null 2>&1; then
    echo "the npm registry ($(npm config get registry)) is unreachable: official Foxglove schemas not fetched" >&2
    exit 3
  fi
  echo "npm ci failed with the registry reachable: tools/foxglove-schemas/package-lock.json does not install" >&2
  exit 1
fi
node export.js
