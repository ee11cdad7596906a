#!/usr/bin/env bash
# Installs the system ffmpeg (used by `geoaware import rig` to decode videos)
# when it is missing. Debian/Ubuntu, as root (or with sudo).
set -euo pipefail
if command -v ffmpeg >/dev/null && command -v ffprobe >/dev/null; then
  exit 0
fi
bash "$(dirname "$0")/apt_install.sh" ffmpeg
