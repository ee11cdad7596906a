#!/usr/bin/env bash
# Installs the system ffmpeg (used by `geoaware import rig` to decode videos)
# when it is missing. Debian/Ubuntu, as root (or with sudo).
set -euo pipefail
if command -v ffmpeg >/dev/null && command -v ffprobe >/dev/null; then
  exit 0
fi
SUDO=""
if [ "$(id -u)" != 0 ] && command -v sudo >/dev/null; then SUDO=sudo; fi
if ! command -v apt-get >/dev/null; then
  echo "ffmpeg is missing and there is no apt-get: install ffmpeg with your system's package manager" >&2
  exit 1
fi
$SUDO apt-get update -q
$SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends ffmpeg
