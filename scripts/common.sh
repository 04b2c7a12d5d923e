# Sourced by the other scripts: strict mode, the shared build folder, and a step printer.
set -euo pipefail

SANER_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# One stable target folder outside the clone, so fresh clones and CI reuse the same build.
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/saner/target}"
export SANER_CACHE="${SANER_CACHE:-$HOME/.cache/saner}"
cd "$SANER_ROOT"

step() { printf '\n==> %s\n' "$*" >&2; }
