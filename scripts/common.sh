# Sourced by the other scripts: strict mode, the shared build folder, and a step printer.
set -euo pipefail

SANER_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# One stable target folder outside the clone, so fresh clones and CI reuse the same build.
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/saner/target}"
export SANER_CACHE="${SANER_CACHE:-$HOME/.cache/saner}"
cd "$SANER_ROOT"

step() { printf '\n==> %s\n' "$*" >&2; }

# Mesa's Vulkan driver looks for a Wayland display while wgpu probes for a GPU, and without
# XDG_RUNTIME_DIR (a headless machine, CI) it prints "error: XDG_RUNTIME_DIR is invalid"
# for every probe. A private empty folder gives it nothing to find, quietly.
if [ -z "${XDG_RUNTIME_DIR:-}" ]; then
  export XDG_RUNTIME_DIR="${TMPDIR:-/tmp}/saner-runtime-$(id -u)"
  mkdir -p -m 700 "$XDG_RUNTIME_DIR"
fi
