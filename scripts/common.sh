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

# MuJoCo and the Stretch URDF come from their Python packages, unpacked into a folder of
# this clone by scripts/setup (nothing is downloaded at build time). The build links against
# the library there, and the binary finds it through the rpath saner-native's build script
# sets; LD_LIBRARY_PATH covers any other binary that links it.
export SANER_DEPS="${SANER_DEPS:-$SANER_ROOT/.deps}"
export MUJOCO_DYNAMIC_LINK_DIR="$SANER_DEPS/mujoco-lib"
export LD_LIBRARY_PATH="$MUJOCO_DYNAMIC_LINK_DIR${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
export SANER_STRETCH_URDF="${SANER_STRETCH_URDF:-$SANER_DEPS/python/stretch_urdf/SE3/stretch_description_SE3_eoa_wrist_dw3_tool_sg3.urdf}"
# The Python readers the tests compare against (scripts/setup installs them).
export SANER_PYTHONPATH="${SANER_PYTHONPATH:-$SANER_DEPS/pytools}"
# The page: wasm-bindgen's CLI at the version Cargo.lock pins (scripts/setup installs it
# under the cache), the page's folder `saner serve` serves, and the Node packages that drive
# Chromium in the browser test.
SANER_WASM_BINDGEN_VERSION="$(awk '/^name = "wasm-bindgen"$/ { getline; gsub(/[^0-9.]/, ""); print; exit }' "$SANER_ROOT/Cargo.lock")"
export SANER_WASM_BINDGEN_VERSION
export SANER_WASM_BINDGEN="$SANER_CACHE/tools/wasm-bindgen-$SANER_WASM_BINDGEN_VERSION/bin/wasm-bindgen"
export SANER_WWW="${SANER_WWW:-$SANER_ROOT/www}"
export SANER_CHROMIUM="${SANER_CHROMIUM:-/usr/bin/chromium}"
