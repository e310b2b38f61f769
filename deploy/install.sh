#!/usr/bin/env bash
# Installs the Actor-Reasoner stack on a vehicle computer as systemd services.
#
#   deploy/install.sh                 build, install, create the user, fetch the models
#   deploy/install.sh --no-build      install binaries already built in target/release
#   deploy/install.sh --destdir DIR   stage everything under DIR (no user, no systemctl)
#
# What goes where:
#   /usr/local/bin/ar-*  /usr/local/bin/actor-reasoner     binaries
#   /etc/systemd/system/ar-*.service, actor-reasoner.target units
#   /etc/actor-reasoner/stack.toml                          config (kept if present)
#   /etc/actor-reasoner/zenoh/                              zenoh configurations (bridge ACL,
#                                                           bridge to router, router, monitors);
#                                                           users.txt and bridge-acl.json5 with
#                                                           passwords generated here (0600)
#   /usr/local/share/doc/actor-reasoner/deploy/zenoh/       the templates `credentials` reads
#   /var/lib/actor-reasoner/                                models, memory (user actor-reasoner)
set -euo pipefail

repo="$(cd "$(dirname "$0")/.." && pwd)"
destdir=""
build=1
bindir="${CARGO_TARGET_DIR:-$repo/target}/release"
while [ $# -gt 0 ]; do
  case "$1" in
    --destdir) destdir="$2"; shift 2 ;;
    --no-build) build=0; shift ;;
    --bin-dir) bindir="$2"; build=0; shift 2 ;;
    -h|--help) sed -n '2,16p' "$0"; exit 0 ;;
    *) echo "install.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done

if [ "$build" = 1 ]; then
  (cd "$repo" && cargo build --release --locked -p ar-perception -p ar-reasoner -p ar-actor -p ar-actuation -p ar-bridge -p ar-world -p actor-reasoner --bins)
fi

services="perception reasoner actor actuation bridge world"
for s in $services; do
  [ -x "$bindir/ar-$s" ] || { echo "install.sh: $bindir/ar-$s is missing (build first)" >&2; exit 1; }
done

install -d "$destdir/usr/local/bin" "$destdir/etc/systemd/system" \
  "$destdir/etc/actor-reasoner/zenoh" "$destdir/var/lib/actor-reasoner" \
  "$destdir/usr/local/share/doc/actor-reasoner/deploy"
for s in $services; do
  install -m 0755 "$bindir/ar-$s" "$destdir/usr/local/bin/ar-$s"
done
if [ -x "$bindir/actor-reasoner" ]; then
  install -m 0755 "$bindir/actor-reasoner" "$destdir/usr/local/bin/actor-reasoner"
else
  echo "install.sh: $bindir/actor-reasoner not built: install it to fetch models and train memories" >&2
fi
install -m 0644 "$repo"/deploy/systemd/*.service "$repo"/deploy/systemd/*.target \
  "$destdir/etc/systemd/system/"
if [ ! -e "$destdir/etc/actor-reasoner/stack.toml" ]; then
  install -m 0644 "$repo/deploy/config/stack.toml" "$destdir/etc/actor-reasoner/stack.toml"
fi
# Templates: no password is shipped. A vehicle reaching a router gets its
# bridge-to-router-<vehicle>.json5 from `actor-reasoner credentials router` on the router.
install -d "$destdir/usr/local/share/doc/actor-reasoner/deploy/zenoh"
install -m 0644 "$repo"/deploy/zenoh/*.json5 "$destdir/usr/local/share/doc/actor-reasoner/deploy/zenoh/"
install -m 0644 "$repo/deploy/zenoh/bridge-to-router.json5" "$repo/deploy/zenoh/router.json5" \
  "$repo/deploy/zenoh/monitor-local.json5" "$repo/deploy/zenoh/monitor-remote.json5" \
  "$destdir/etc/actor-reasoner/zenoh/"
# The logins of monitors on the vehicle's own network, generated here (kept when present).
if [ -x "$bindir/actor-reasoner" ]; then
  "$bindir/actor-reasoner" credentials local --templates "$repo/deploy/zenoh" \
    --out "$destdir/etc/actor-reasoner/zenoh"
else
  echo "install.sh: no actor-reasoner binary: run 'actor-reasoner credentials local' before remote access" >&2
fi
install -m 0644 "$repo/deploy/README.md" "$destdir/usr/local/share/doc/actor-reasoner/deploy/"

if [ -n "$destdir" ]; then
  echo "staged under $destdir (no user created, systemd not reloaded)"
  exit 0
fi

if ! id -u actor-reasoner >/dev/null 2>&1; then
  useradd --system --home-dir /var/lib/actor-reasoner --shell /usr/sbin/nologin actor-reasoner
fi
chown -R actor-reasoner:actor-reasoner /var/lib/actor-reasoner
# The bridge (user actor-reasoner) reads its logins; no one else may.
for f in users.txt bridge-acl.json5; do
  [ -e "/etc/actor-reasoner/zenoh/$f" ] && chown actor-reasoner:actor-reasoner "/etc/actor-reasoner/zenoh/$f"
done
if [ -x /usr/local/bin/actor-reasoner ]; then
  runuser -u actor-reasoner -- env AR_MODEL_DIR=/var/lib/actor-reasoner/models \
    /usr/local/bin/actor-reasoner models fetch
fi
systemctl daemon-reload
cat <<'NEXT'
installed. Next:
  1. edit /etc/actor-reasoner/stack.toml (vehicle, map origin, V2V port, memory path)
  2. put a trained memory at the [actor] memory path, e.g.
       runuser -u actor-reasoner -- env AR_MODEL_DIR=/var/lib/actor-reasoner/models \
         actor-reasoner train --scenario all --episodes 200 --memory /var/lib/actor-reasoner/memory.sqlite
  3. systemctl enable --now actor-reasoner.target
  4. journalctl -fu 'ar-*'    and    systemctl status 'ar-*'
NEXT
