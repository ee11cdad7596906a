#!/usr/bin/env bash
# Installs Debian's Slurm and munge (the sweep's test on a real one-node
# Slurm, tests/sweep_slurm.rs, which starts and stops the daemons itself)
# when they are missing. Debian/Ubuntu, as root (or with sudo).
set -euo pipefail
if command -v slurmctld >/dev/null && command -v slurmd >/dev/null && command -v sbatch >/dev/null \
    && command -v munged >/dev/null; then
  exit 0
fi
bash "$(dirname "$0")/apt_install.sh" slurm-wlm munge
