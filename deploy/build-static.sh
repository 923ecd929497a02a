#!/usr/bin/env bash
# Build the fully static x86_64 `mosts` binary and check it, or only check a given binary.
#
#   deploy/build-static.sh [--target-dir DIR] [--no-ipc-check]
#   deploy/build-static.sh --check-only PATH [--no-ipc-check]
#
# Build: glibc with `-C target-feature=+crt-static` (a static-pie executable) on
# x86_64-unknown-linux-gnu, in its own target directory (default target/static) so the normal
# target/ is not rebuilt. The binary ends up at <DIR>/x86_64-unknown-linux-gnu/release/mosts.
# (musl, x86_64-unknown-linux-musl, is installable with rustup but has not been built or
# checked here; this script does not offer it.)
#
# Checks (all of them fail the script):
#   1. linkage: no PT_INTERP program header and no DT_NEEDED entry (an ELF reader in Python 3,
#      else readelf); `file` and `ldd` too where installed (a fresh machine may lack `file`);
#   2. it runs: `--version`, `config --print-default` (must equal deploy/mosts.toml), `c-header`;
#   3. iceoryx2 works in it: the static `mosts fake-publisher` serves a dynamically linked
#      `examples/planner` (target/release/examples/planner, rebuilt if stale) for 5 frames under a
#      unique prefix and root. Skipped with --no-ipc-check.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"

target_dir="target/static"
triple="x86_64-unknown-linux-gnu"
check_only=""
ipc_check=1
while [ $# -gt 0 ]; do
    case "$1" in
        --target-dir) target_dir="$2"; shift 2 ;;
        --check-only) check_only="$2"; shift 2 ;;
        --no-ipc-check) ipc_check=0; shift ;;
        -h|--help) sed -n '2,20p' "$0"; exit 0 ;;
        *) echo "build-static.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
done

fail() { echo "build-static.sh: FAIL: $*" >&2; exit 1; }
step() { echo "build-static.sh: $*"; }

# --- 1. linkage ------------------------------------------------------------------------------
# An executable is fully static when the kernel needs no program interpreter (PT_INTERP) and it
# names no shared library (DT_NEEDED). A static-pie binary still has PT_DYNAMIC, for its own
# relocations, so PT_DYNAMIC alone is fine.
elf_check() {
    local bin="$1"
    if command -v python3 >/dev/null 2>&1; then
        python3 - "$bin" <<'PY'
import struct, sys
path = sys.argv[1]
data = open(path, "rb").read()
if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:
    sys.exit(f"{path}: not a little-endian ELF64 file")
e_phoff, = struct.unpack_from("<Q", data, 0x20)
e_phentsize, e_phnum = struct.unpack_from("<HH", data, 0x36)
interp, dynamic = None, None
loads = []
for i in range(e_phnum):
    p_type, _, p_offset, p_vaddr, _, p_filesz, _, _ = struct.unpack_from(
        "<IIQQQQQQ", data, e_phoff + i * e_phentsize)
    if p_type == 3:
        interp = data[p_offset:p_offset + p_filesz].rstrip(b"\0").decode(errors="replace")
    elif p_type == 2:
        dynamic = (p_offset, p_filesz)
if interp is not None:
    sys.exit(f"{path}: dynamically linked: program interpreter {interp}")
needed = 0
if dynamic is not None:
    off, size = dynamic
    for j in range(0, size, 16):
        tag, _ = struct.unpack_from("<qQ", data, off + j)
        if tag == 0:
            break
        if tag == 1:
            needed += 1
if needed:
    sys.exit(f"{path}: dynamically linked: {needed} DT_NEEDED shared libraries")
kind = "static-pie" if dynamic is not None else "static"
print(f"elf: no PT_INTERP, no DT_NEEDED ({kind})")
PY
    elif command -v readelf >/dev/null 2>&1; then
        if readelf -lW "$bin" | grep -q 'INTERP'; then
            fail "$bin has a PT_INTERP program header (dynamically linked)"
        fi
        if readelf -dW "$bin" 2>/dev/null | grep -q '(NEEDED)'; then
            fail "$bin needs shared libraries: $(readelf -dW "$bin" | grep '(NEEDED)' | tr -s ' ')"
        fi
        echo "elf: no PT_INTERP, no DT_NEEDED (readelf)"
    else
        fail "neither python3 nor readelf is available to read the ELF headers"
    fi
}

check_linkage() {
    local bin="$1"
    [ -x "$bin" ] || fail "$bin is not an executable file"
    elf_check "$bin" || fail "$bin is not fully static"
    if command -v file >/dev/null 2>&1; then
        local f
        f="$(file -b "$bin")"
        echo "file: $f"
        case "$f" in
            *"dynamically linked"*) fail "file(1) says $bin is dynamically linked" ;;
            *"statically linked"*|*"static-pie linked"*) ;;
            *) fail "file(1) does not say static: $f" ;;
        esac
    else
        echo "file: not installed, skipped (the ELF check above decides)"
    fi
    if command -v ldd >/dev/null 2>&1; then
        local l
        # ldd exits 1 for a static binary; its message is what counts.
        l="$(ldd "$bin" 2>&1 || true)"
        echo "ldd: $l"
        case "$l" in
            *"not a dynamic executable"*|*"statically linked"*) ;;
            *) fail "ldd lists shared libraries for $bin" ;;
        esac
    else
        echo "ldd: not installed, skipped"
    fi
}

# --- 2. it runs --------------------------------------------------------------------------------
check_runs() {
    local bin="$1"
    local v
    v="$("$bin" --version)" || fail "$bin --version"
    echo "version: $v"
    "$bin" config --print-default | cmp -s - deploy/mosts.toml \
        || fail "$bin config --print-default differs from deploy/mosts.toml"
    "$bin" c-header | grep -q '#define' || fail "$bin c-header printed no header"
    echo "runs: --version, config --print-default, c-header ok"
}

# --- 3. iceoryx2 in the static binary, against a dynamic subscriber ---------------------------
check_ipc() {
    local bin="$1"
    local planner="target/release/examples/planner"
    # Up to date with the sources (a no-op when `cargo test --release` built it already).
    step "building the dynamic examples/planner (normal target dir)"
    cargo build --release --locked --example planner
    local tag="static$$-$(date +%s)"
    local root="/tmp/mosts-$tag"
    local log
    log="$(mktemp)"
    "$bin" fake-publisher --prefix "$tag/" --root "$root" --rate-hz 50 >"$log" 2>&1 &
    local pub=$!
    # Stop the publisher (by its PID) and remove the root whatever happens below.
    trap 'kill "$pub" 2>/dev/null || true; wait "$pub" 2>/dev/null || true; rm -rf "$root" "$log"' RETURN
    local i
    for i in $(seq 100); do
        grep -q "fake-publisher ready" "$log" && break
        kill -0 "$pub" 2>/dev/null || { cat "$log" >&2; fail "static fake-publisher exited early"; }
        sleep 0.1
    done
    grep -q "fake-publisher ready" "$log" || { cat "$log" >&2; fail "static fake-publisher not ready after 10 s"; }
    local out
    out="$("$planner" --frames 5 --prefix "$tag/" --root "$root" --timeout-s 10)" \
        || { echo "$out" >&2; cat "$log" >&2; fail "dynamic planner against the static publisher"; }
    local n
    n="$(printf '%s\n' "$out" | grep -c '^seq ')"
    [ "$n" -eq 5 ] || { echo "$out" >&2; fail "planner printed $n frames, wanted 5"; }
    printf '%s\n' "$out" | head -n 2
    echo "ipc: a dynamic planner received 5 frames from the static fake-publisher"
}

if [ -n "$check_only" ]; then
    bin="$check_only"
else
    step "building $triple static binary in $target_dir"
    start=$(date +%s)
    RUSTFLAGS="${RUSTFLAGS:-} -C target-feature=+crt-static" cargo build --release --locked --target "$triple" \
        --target-dir "$target_dir" --bin mosts
    step "build took $(( $(date +%s) - start )) s"
    bin="$target_dir/$triple/release/mosts"
fi

step "checking $bin ($(du -h "$bin" | cut -f1))"
check_linkage "$bin"
check_runs "$bin"
if [ "$ipc_check" -eq 1 ]; then
    check_ipc "$bin"
fi
step "OK: $bin is fully static and works"
