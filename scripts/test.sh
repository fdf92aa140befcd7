#!/usr/bin/env bash
# Set up (scripts/setup.sh) and run the whole test suite: lint, then pytest.
# Real reference data is found through SYNTHVO_REFDATA (default: ../shared/data when present).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export PYOPENGL_PLATFORM=osmesa
if [ -z "${SYNTHVO_REFDATA:-}" ] && [ -d ../shared/data ]; then
    SYNTHVO_REFDATA="$(cd ../shared/data && pwd)"
    export SYNTHVO_REFDATA
fi
.venv/bin/ruff check .
.venv/bin/python -m pytest -q "$@"
