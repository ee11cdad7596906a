#!/usr/bin/env bash
# The README's first command: installs the software Vulkan driver if no
# adapter is usable, builds, prints the adapter and trains the engine's
# autoencoder example.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/install_driver.sh
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
cargo build --release
./target/release/geoaware info
cargo run --release --example autoencoder -- 300
