#!/usr/bin/env bash
# One-time, idempotent set-up: Debian packages, the project venv, the package.
#   scripts/setup.sh            (VENV=.venv by default)
# A second run only checks and takes a few seconds.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PY=/usr/bin/python3
pkgs=$(grep -vE '^\s*(#|$)' workflow/envs/debian-packages.txt)

missing=()
for p in $pkgs; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "setup: installing Debian packages: ${missing[*]}"
  [ "$(id -u)" = 0 ] || { echo "setup: need root to install Debian packages (run as root or install: ${missing[*]})" >&2; exit 1; }
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -q
  apt-get install -y -q --no-install-recommends "${missing[@]}"
fi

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
