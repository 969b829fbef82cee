#!/usr/bin/env bash
# Run the whole test suite, slow and e2e tests included (set-up included): bash scripts/test.sh [pytest args]
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
# The browser tests drive Debian's chromium through the playwright package
# (never playwright's own browser download).
if ! command -v chromium >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "continuum: installing Debian's chromium for the browser tests" >&2
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) >&2 \
      || echo "continuum: could not install chromium; the browser tests will be skipped" >&2
  else
    echo "continuum: chromium not found and cannot apt-get it; the browser tests will be skipped" >&2
  fi
fi
cd "$ROOT"
# pyproject's addopts leave out the slow and e2e tests (a plain `pytest` is the quick run); this
# command selects every test instead. A -m given on our command line comes later and wins.
exec "$VENV/bin/python" -m pytest -m "slow or not slow" "$@"
