#!/usr/bin/env bash
# Installs Debian packages with apt-get (as root, or with sudo):
#
#   tools/apt_install.sh PACKAGE ...
#
# Without apt-get it says which packages to install by other means and fails.
set -euo pipefail
[ $# -gt 0 ] || { echo "usage: $0 PACKAGE ..." >&2; exit 2; }
SUDO=""
if [ "$(id -u)" != 0 ] && command -v sudo >/dev/null; then SUDO=sudo; fi
if ! command -v apt-get >/dev/null; then
  echo "there is no apt-get: install $* with your system's package manager" >&2
  exit 1
fi
$SUDO apt-get update -q
$SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "$@"
