#!/usr/bin/env bash
# The README's first command: installs the software Vulkan driver if no
# adapter is usable, builds, prints the adapter, renders the default studio
# capture to data/studio, validates it, writes a contact sheet, trains stage
# one with configs/demo.toml into runs/demo and evaluates it (eval-nvs).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/install_driver.sh
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
cargo build --release
./target/release/geoaware info
./target/release/geoaware studio --out data/studio --contact-sheet data/studio_sheet.png
./target/release/geoaware validate data/studio
if [ -e runs/demo/checkpoint.safetensors ]; then
  echo "runs/demo already holds a run (delete runs/demo to train again); evaluating it"
else
  ./target/release/geoaware train --config configs/demo.toml --out runs/demo
fi
./target/release/geoaware eval-nvs --run runs/demo
