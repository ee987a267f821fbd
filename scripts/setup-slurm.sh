#!/usr/bin/env bash
# The SLURM path on top of scripts/setup.sh: the executor plugin in the venv (pinned) and, for the
# test cluster of `make test-slurm`, Debian's SLURM, munge and MariaDB (needs root; idempotent).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
pkgs=$(grep -vE '^\s*(#|$)' workflow/envs/slurm-packages.txt)
missing=()
for p in $pkgs; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "setup-slurm: installing Debian packages: ${missing[*]}"
  [ "$(id -u)" = 0 ] || { echo "setup-slurm: need root to install: ${missing[*]}" >&2; exit 1; }
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -q
  # the tests start their own daemons in a temporary folder, on free ports: system services (if the
  # packages start any) are left alone
  apt-get install -y -q --no-install-recommends "${missing[@]}"
fi
"$VENV/bin/python" -c "import snakemake_executor_plugin_slurm" 2>/dev/null || {
  echo "setup-slurm: pip install the SLURM executor plugin (workflow/envs/slurm-constraints.txt)"
  PIP_DISABLE_PIP_VERSION_CHECK=1 "$VENV/bin/python" -m pip install -q -c "$VENV/debian-constraints.txt" \
    -r workflow/envs/slurm-constraints.txt
}
echo "setup-slurm: ok ($("$VENV/bin/python" -m pip show snakemake-executor-plugin-slurm | grep ^Version))"
