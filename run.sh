#!/usr/bin/env bash
# Quick start, main job: installs into .venv if needed, then plans the paper's figure scenarios
# and writes their pictures to out/figures/.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/tools/env.sh"
cd "$AUGV_ROOT"
exec augv figures --out out/figures "$@"
