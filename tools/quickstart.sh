#!/usr/bin/env bash
# The README's first command: installs the software Vulkan driver if no
# adapter is usable, builds, prints the adapter and runs the main job end to
# end with `geoaware demo --out runs/demo`: renders the default studio capture
# into runs/demo/data, trains stage one with configs/demo.toml into
# runs/demo/nvs, trains the pose MLP on 10% of S1 into runs/demo/pose,
# evaluates both on the held-out subjects S9 and S11, renders a turntable into
# runs/demo/views and prints a summary. Finished stages are reused when it is
# run again (delete runs/demo to start over).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/install_driver.sh
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
cargo build --release
./target/release/geoaware info
./target/release/geoaware demo --out runs/demo
