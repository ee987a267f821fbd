#!/usr/bin/env bash
# Build a root filesystem of the *other* supported Debian release (bookworm <-> trixie)
# under .other-release/, install the project's Debian packages in it, copy the
# working tree in and run the test command there.
#   scripts/other-release.sh [make-target]   (default: test)
#   RELEASE=bookworm scripts/other-release.sh  (a fresh root filesystem of a chosen release)
set -euo pipefail
cd "$(dirname "$0")/.."
top=$PWD
target=${1:-test}

host=$(. /etc/os-release; echo "${VERSION_CODENAME}")
case "${RELEASE:-$host}" in
  bookworm) other=trixie ;;
  trixie)   other=bookworm ;;
  *) echo "other-release: unsupported release '${RELEASE:-$host}' (need bookworm or trixie)" >&2; exit 2 ;;
esac
if [ -n "${RELEASE:-}" ]; then other=$RELEASE; fi
root=$top/.other-release/$other
mirror=${DEBIAN_MIRROR:-http://deb.debian.org/debian}

need() { command -v "$1" >/dev/null || { echo "other-release: '$1' missing (apt-get install $2)" >&2; exit 2; }; }
need debootstrap debootstrap

if [ ! -x "$root/usr/bin/python3" ] || [ ! -f "$root/.packages-done" ]; then
  if [ ! -f "$root/.debootstrap-done" ]; then
    echo "other-release: debootstrap $other into $root"
    rm -rf "$root"; mkdir -p "$root"
    t0=$(date +%s)
    debootstrap --variant=minbase --components=main "$other" "$root" "$mirror" > "$top/.other-release/debootstrap-$other.log" 2>&1 \
      || { echo "other-release: debootstrap failed, see .other-release/debootstrap-$other.log" >&2; exit 1; }
    echo "other-release: debootstrap took $(( $(date +%s) - t0 )) s"
    touch "$root/.debootstrap-done"
  fi
fi

mounted=()
cleanup() { for m in "${mounted[@]}"; do umount -l "$m" 2>/dev/null || true; done; }
trap cleanup EXIT
for fs in proc sys dev; do
  mountpoint -q "$root/$fs" || { mount --bind "/$fs" "$root/$fs"; mounted+=("$root/$fs"); }
done
cp /etc/resolv.conf "$root/etc/resolv.conf" 2>/dev/null || true
# Trust what the host trusts (a site CA for the package registries, if any).
envs=(PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin HOME=/root LANG=C.UTF-8
      CI="${CI:-}" OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1)
if [ -f /etc/ssl/certs/ca-certificates.crt ]; then
  mkdir -p "$root/etc/ssl/certs"
  cp /etc/ssl/certs/ca-certificates.crt "$root/etc/ssl/certs/host-ca-certificates.crt"
  envs+=(PIP_CERT=/etc/ssl/certs/host-ca-certificates.crt SSL_CERT_FILE=/etc/ssl/certs/host-ca-certificates.crt
         REQUESTS_CA_BUNDLE=/etc/ssl/certs/host-ca-certificates.crt)
fi
while IFS= read -r kv; do envs+=("$kv"); done < <(env | grep -E '^PIP_(INDEX_URL|EXTRA_INDEX_URL|TRUSTED_HOST|DEFAULT_TIMEOUT)=' || true)

# Fresh copy of the working tree (tracked and untracked, not ignored files).
dest=$root/opt/liverstudy
rm -rf "$dest"; mkdir -p "$dest"
git ls-files -co --exclude-standard -z | tar --null -T - -cf - | tar -xf - -C "$dest"

echo "other-release: running 'make $target' in Debian $other"
t0=$(date +%s)
chroot "$root" /usr/bin/env -i "${envs[@]}" \
  bash -c "apt-get -q update >/dev/null && apt-get install -y -q --no-install-recommends make ca-certificates >/dev/null && cd /opt/liverstudy && make $target"
touch "$root/.packages-done"
echo "other-release: 'make $target' in $other took $(( $(date +%s) - t0 )) s"
