#!/usr/bin/env bash
# Install (or upgrade) mosts as a systemd service. Run as root on the robot, from the repository
# or from an unpacked release holding the same deploy/ folder.
#
#   deploy/install.sh [--binary PATH] [--destdir DIR] [--no-systemctl]
#
# --binary   the binary to install (default: the static one from deploy/build-static.sh,
#            target/static/x86_64-unknown-linux-gnu/release/mosts)
# --destdir  install under DIR instead of / (packaging, tests); implies --no-systemctl
# --no-systemctl  do not run systemd-sysusers, systemd-tmpfiles and systemctl daemon-reload
#
# Installs:
#   /usr/local/bin/mosts                      the binary (replaced on upgrade)
#   /etc/systemd/system/mosts.service         the unit (replaced on upgrade)
#   /etc/sysusers.d/mosts.conf                the "mosts" user
#   /etc/tmpfiles.d/mosts.conf                /run/mosts at boot
#   /etc/mosts/mosts.toml                     the documented defaults with
#                                             publish.root_path = "/run/mosts"; never overwritten
#   /usr/local/share/doc/mosts/README.md      deploy/README.md
# It does not enable or start the service: `systemctl enable --now mosts` (first install) or
# `systemctl restart mosts` (upgrade) is yours to run.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
binary="$here/../target/static/x86_64-unknown-linux-gnu/release/mosts"
destdir=""
systemctl_steps=1
while [ $# -gt 0 ]; do
    case "$1" in
        --binary) binary="$2"; shift 2 ;;
        --destdir) destdir="$2"; systemctl_steps=0; shift 2 ;;
        --no-systemctl) systemctl_steps=0; shift ;;
        -h|--help) sed -n '2,22p' "$0"; exit 0 ;;
        *) echo "install.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
done

# The iceoryx2 root of the service: RuntimeDirectory=mosts in the unit.
root_path="/run/mosts"
dev_root_line='root_path = "/tmp/mosts-iceoryx2"'

fail() { echo "install.sh: FAIL: $*" >&2; exit 1; }
[ -x "$binary" ] || fail "no binary at $binary (build it with deploy/build-static.sh or pass --binary)"
grep -q "^RuntimeDirectory=mosts$" "$here/mosts.service" \
    || fail "deploy/mosts.service no longer says RuntimeDirectory=mosts; update root_path here"

install -D -m 0755 "$binary" "$destdir/usr/local/bin/mosts"
install -D -m 0644 "$here/mosts.service" "$destdir/etc/systemd/system/mosts.service"
install -D -m 0644 "$here/mosts.sysusers" "$destdir/etc/sysusers.d/mosts.conf"
install -D -m 0644 "$here/mosts.tmpfiles" "$destdir/etc/tmpfiles.d/mosts.conf"
install -D -m 0644 "$here/README.md" "$destdir/usr/local/share/doc/mosts/README.md"
echo "install.sh: installed $("$destdir/usr/local/bin/mosts" --version)"

config="$destdir/etc/mosts/mosts.toml"
if [ -e "$config" ]; then
    # Upgrade: keep the operator's file, but it must still parse with the new binary.
    resolved="$("$destdir/usr/local/bin/mosts" config --check "$config")" \
        || fail "$config does not validate with the new binary (see the message above)"
    grep -q "^root_path = \"$root_path\"$" <<<"$resolved" \
        || echo "install.sh: WARNING: $config does not set publish.root_path = \"$root_path\"" \
                "(the unit's RuntimeDirectory); planners outside the service will not see it" >&2
    echo "install.sh: kept $config"
else
    install -d -m 0755 "$destdir/etc/mosts"
    tmp="$(mktemp)"
    "$destdir/usr/local/bin/mosts" config --print-default \
        | sed "s|^$dev_root_line\$|root_path = \"$root_path\"|" >"$tmp"
    grep -q "^root_path = \"$root_path\"$" "$tmp" \
        || { rm -f "$tmp"; fail "the default config has no line '$dev_root_line' to point at $root_path"; }
    "$destdir/usr/local/bin/mosts" config --check "$tmp" >/dev/null \
        || { rm -f "$tmp"; fail "the generated config does not validate"; }
    install -m 0644 "$tmp" "$config"
    rm -f "$tmp"
    echo "install.sh: wrote $config (defaults, publish.root_path = \"$root_path\")"
fi

if [ "$systemctl_steps" -eq 1 ]; then
    systemd-sysusers /etc/sysusers.d/mosts.conf
    systemd-tmpfiles --create /etc/tmpfiles.d/mosts.conf
    systemctl daemon-reload
    echo "install.sh: done; first install: systemctl enable --now mosts; upgrade: systemctl restart mosts"
fi
