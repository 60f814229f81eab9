#!/usr/bin/env bash
# Quick start, main job: installs into .venv if needed, then drives the simulated mission in real
# time — the vehicle process `augv run` against the simulated GPS, lasers and VCU (the default
# scenario loop-1km, about four minutes) — and writes the run directory out/sim/loop-1km-seed*/.
# A second run is refused while that directory holds the first: `./run.sh --force` replaces it,
# `./run.sh --out DIR` puts the run elsewhere.
# Arguments go to `augv sim` (e.g. `./run.sh paper-fig8`, or `./run.sh --fast` where no private
# network namespace can be made).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/tools/env.sh"
cd "$AUGV_ROOT"
exec augv sim "$@"
