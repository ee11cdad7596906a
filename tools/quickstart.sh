#!/usr/bin/env bash
# The README's first command: installs the software Vulkan driver if no
# adapter is usable, builds, prints the adapter, renders the default studio
# capture to data/studio, validates it, writes a contact sheet, and trains the
# engine's autoencoder example.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/install_driver.sh
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
cargo build --release
./target/release/geoaware info
./target/release/geoaware studio --out data/studio --contact-sheet data/studio_sheet.png
./target/release/geoaware validate data/studio
cargo run --release --example autoencoder -- 300
