#!/usr/bin/env bash
# Build the adp-bridge Debian package with dpkg-deb: the binary, the systemd unit, the
# hardware config (a conffile) and the docs.
#
#   scripts/build_deb.sh [OUT_DIR]        (default OUT_DIR: target/debian)
#
# Env: ADP_BRIDGE_BIN  the binary to package; default: `cargo build --release` and
#                      target/release/adp-bridge. CI packages the debug binary it already
#                      built (a release build is a second full build, fat LTO).
# Prints the path of the .deb on its last line. Why not cargo-deb: docs/hardware.md,
# "Installing the service".
set -euo pipefail
cd "$(dirname "$0")/.."

out=${1:-target/debian}
if [[ -z "${ADP_BRIDGE_BIN:-}" ]]; then
    cargo build --release --bin adp-bridge >&2
    ADP_BRIDGE_BIN=target/release/adp-bridge
fi
[[ -x "$ADP_BRIDGE_BIN" ]] || { echo "build_deb: no binary at $ADP_BRIDGE_BIN" >&2; exit 2; }

version=$(sed -n 's/^version = "\(.*\)"/\1/p' Cargo.toml | head -1)
arch=$(dpkg --print-architecture)
pkg=adp-bridge
root=$(mktemp -d)
trap 'rm -rf "$root"' EXIT
stage="$root/$pkg"

install -d "$stage/DEBIAN" "$stage/usr/bin" "$stage/usr/lib/systemd/system" \
    "$stage/etc/adp-bridge" "$stage/usr/share/doc/$pkg"
# The debug symbols stay out of the package (the debug build's binary is ~160 MB with them).
objcopy --strip-debug "$ADP_BRIDGE_BIN" "$stage/usr/bin/adp-bridge"
chmod 755 "$stage/usr/bin/adp-bridge"
install -m 644 deploy/debian/adp-bridge.service "$stage/usr/lib/systemd/system/adp-bridge.service"
install -m 644 deploy/bridge.toml "$stage/etc/adp-bridge/bridge.toml"
install -m 644 docs/hardware.md "$stage/usr/share/doc/$pkg/hardware.md"
install -m 644 configs/bridge.toml "$stage/usr/share/doc/$pkg/bridge.toml"
install -m 644 CHANGELOG.md "$stage/usr/share/doc/$pkg/changelog.md"
printf 'adp-bridge %s\nLicense: MIT OR Apache-2.0\n' "$version" >"$stage/usr/share/doc/$pkg/copyright"

# Shared-library dependencies of the binary (dpkg-shlibdeps wants a debian/control beside it).
depends="libc6, libgcc-s1"
mkdir -p "$root/src/debian"
printf 'Source: %s\n\nPackage: %s\nArchitecture: any\n' "$pkg" "$pkg" >"$root/src/debian/control"
if found=$(cd "$root/src" && dpkg-shlibdeps -O "$stage/usr/bin/adp-bridge" 2>/dev/null); then
    depends=${found#shlibs:Depends=}
fi

size=$(du -sk "$stage" | cut -f1)
cat >"$stage/DEBIAN/control" <<EOF
Package: $pkg
Version: $version
Architecture: $arch
Maintainer: adp-bridge developers <adp-bridge@localhost>
Installed-Size: $size
Depends: $depends
Section: misc
Priority: optional
Description: MAVLink offboard bridge for PX4 / ArduPilot quadrotors (ESO + critic-only ADP)
 Runs on a companion computer as the systemd service adp-bridge.service: waits for
 the autopilot on /etc/adp-bridge/bridge.toml's link without a timeout, idles, and
 flies the configured mission only on a trigger (SIGUSR1 or MAV_CMD_MISSION_START)
 unless mission.start = "at_boot". The unit is installed disabled and stopped.
EOF
echo /etc/adp-bridge/bridge.toml >"$stage/DEBIAN/conffiles"
# Installed disabled and stopped (never flying on install): only systemd's view is refreshed.
cat >"$stage/DEBIAN/postinst" <<'EOF'
#!/bin/sh
set -e
if [ -d /run/systemd/system ]; then systemctl daemon-reload || true; fi
exit 0
EOF
cat >"$stage/DEBIAN/prerm" <<'EOF'
#!/bin/sh
set -e
if [ -d /run/systemd/system ] && [ "$1" = remove ]; then
    systemctl stop adp-bridge.service || true
fi
exit 0
EOF
cat >"$stage/DEBIAN/postrm" <<'EOF'
#!/bin/sh
set -e
if [ -d /run/systemd/system ]; then systemctl daemon-reload || true; fi
exit 0
EOF
chmod 755 "$stage/DEBIAN/postinst" "$stage/DEBIAN/prerm" "$stage/DEBIAN/postrm"

mkdir -p "$out"
deb="$out/${pkg}_${version}_${arch}.deb"
dpkg-deb --root-owner-group -Zgzip --build "$stage" "$deb" >&2
echo "$deb"
