#!/usr/bin/env bash
# Installs Debian's Chromium and chromedriver (the viewer's browser test,
# tests/serve_browser.rs) when they are missing. Debian/Ubuntu, as root (or
# with sudo).
set -euo pipefail
if [ -x /usr/bin/chromium ] && [ -x /usr/bin/chromedriver ]; then
  exit 0
fi
SUDO=""
if [ "$(id -u)" != 0 ] && command -v sudo >/dev/null; then SUDO=sudo; fi
if ! command -v apt-get >/dev/null; then
  echo "chromium / chromedriver are missing and there is no apt-get: install them with your system's package manager" >&2
  exit 1
fi
$SUDO apt-get update -q
$SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends chromium chromium-driver
