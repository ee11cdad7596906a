#!/usr/bin/env bash
# Installs Debian's Chromium and chromedriver (the viewer's browser test,
# tests/serve_browser.rs) when they are missing. Debian/Ubuntu, as root (or
# with sudo).
set -euo pipefail
if [ -x /usr/bin/chromium ] && [ -x /usr/bin/chromedriver ]; then
  exit 0
fi
bash "$(dirname "$0")/apt_install.sh" chromium chromium-driver
