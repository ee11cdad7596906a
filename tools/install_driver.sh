#!/usr/bin/env bash
# Installs Mesa's software Vulkan driver (lavapipe) when no Vulkan adapter is
# usable. Debian/Ubuntu, as root (or with sudo). On Debian 12 it takes Mesa 25
# from bookworm-backports, which runs our kernels faster than Mesa 22.3.
set -euo pipefail
SUDO=""
if [ "$(id -u)" != 0 ] && command -v sudo >/dev/null; then SUDO=sudo; fi
if ls /usr/share/vulkan/icd.d/*.json >/dev/null 2>&1 && [ -e /usr/lib/x86_64-linux-gnu/libvulkan.so.1 -o -e /usr/lib/aarch64-linux-gnu/libvulkan.so.1 ]; then
  exit 0
fi
if ! command -v apt-get >/dev/null; then
  echo "no Vulkan driver found and no apt-get: install your GPU's Vulkan driver or Mesa's lavapipe" >&2
  exit 1
fi
if [ -f /etc/debian_version ] && grep -q '^12' /etc/debian_version \
   && ! grep -rqs bookworm-backports /etc/apt/sources.list /etc/apt/sources.list.d/; then
  printf 'Types: deb\nURIs: http://deb.debian.org/debian\nSuites: bookworm-backports\nComponents: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n' \
    | $SUDO tee /etc/apt/sources.list.d/backports.sources >/dev/null
fi
$SUDO apt-get update -q
if grep -rqs bookworm-backports /etc/apt/sources.list.d/; then
  $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -q -t bookworm-backports mesa-vulkan-drivers
fi
$SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -q mesa-vulkan-drivers libvulkan1
