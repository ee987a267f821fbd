#!/usr/bin/env bash
# One-time, idempotent set-up: Debian packages, the project venv, the package.
#   scripts/setup.sh            (VENV=.venv by default)
# A second run only checks and takes a few seconds.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PY=/usr/bin/python3
scripts/debian-packages.sh workflow/envs/debian-packages.txt

if [ ! -x "$VENV/bin/python" ]; then
  echo "setup: creating $VENV from $PY (--system-site-packages)"
  "$PY" -m venv --system-site-packages "$VENV"
fi

# Pin everything Debian provides that DOLFINx links against, so pip can never replace it.
constraints=$VENV/debian-constraints.txt
"$VENV/bin/python" - > "$constraints" <<'PYEOF'
import importlib.metadata as md
for dist in ("numpy", "scipy", "petsc4py", "mpi4py", "h5py", "cffi", "netCDF4", "matplotlib", "pandas"):
    try:
        print(f"{dist}=={md.version(dist)}")
    except md.PackageNotFoundError:
        pass
PYEOF

stamp=$VENV/.liverstudy-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ] || ! cmp -s "$constraints" "$stamp"; then
  echo "setup: pip install -e .[test] (constrained to Debian's numpy/scipy/petsc4py/...)"
  PIP_DISABLE_PIP_VERSION_CHECK=1 "$VENV/bin/python" -m pip install -q -c "$constraints" -e ".[test]"
  cp "$constraints" "$stamp"
fi
"$VENV/bin/python" -c "import dolfinx, liverstudy, snakemake; print('setup: ok (DOLFINx', dolfinx.__version__ + ', liverstudy', liverstudy.__version__ + ')')"
