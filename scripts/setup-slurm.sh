#!/usr/bin/env bash
# The SLURM path on top of scripts/setup.sh: the executor plugin in the venv (pinned) and, for the
# test cluster of `make test-slurm`, Debian's SLURM, munge and MariaDB (needs root; idempotent).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
# the tests start their own daemons in a temporary folder, on free ports: system services (if the
# packages start any) are left alone
scripts/debian-packages.sh workflow/envs/slurm-packages.txt
pinned=$(sed -n 's/^snakemake-executor-plugin-slurm==//p' workflow/envs/slurm-constraints.txt)
have=$("$VENV/bin/python" -c "import importlib.metadata as m; print(m.version('snakemake-executor-plugin-slurm'))" \
       2>/dev/null || true)
if [ "$have" != "$pinned" ]; then
  echo "setup-slurm: pip install the SLURM executor plugin $pinned (workflow/envs/slurm-constraints.txt)"
  PIP_DISABLE_PIP_VERSION_CHECK=1 "$VENV/bin/python" -m pip install -q -c "$VENV/debian-constraints.txt" \
    -r workflow/envs/slurm-constraints.txt
fi
echo "setup-slurm: ok ($("$VENV/bin/python" -m pip show snakemake-executor-plugin-slurm | grep ^Version))"
