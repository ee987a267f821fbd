#!/usr/bin/env bash
# Install the Debian packages of a list file (one per line, # comments) that are missing; idempotent.
#   scripts/debian-packages.sh workflow/envs/debian-packages.txt
set -euo pipefail
list=$1
pkgs=$(grep -vE '^\s*(#|$)' "$list")
missing=()
for p in $pkgs; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "setup: installing Debian packages ($list): ${missing[*]}"
  [ "$(id -u)" = 0 ] || { echo "setup: need root to install Debian packages (run as root or install: ${missing[*]})" >&2; exit 1; }
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -q
  apt-get install -y -q --no-install-recommends "${missing[@]}"
fi
