#!/usr/bin/env bash
# Run the browser app on its default scenario (set-up included):
#   bash scripts/app.sh [--port 8080] [--scenario NAME|FILE] [--host 127.0.0.1] [--output-dir DIR]
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
exec "$VENV/bin/continuum-app" "$@"
