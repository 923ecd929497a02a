#!/usr/bin/env bash
# Link the real held-out photos (never trained on) into plain folders, for tools that take a
# texture folder (e.g. `synthetic.texture_dir` of a drivable-area set made of real floors):
#
#   deploy/link-real-holdout.sh [SHARED_TEXTURES] [OUT]
#
# SHARED_TEXTURES defaults to ../shared/textures beside the repository, OUT to target/real-holdout.
# Writes OUT/floors/<carpet|tiles|wood>/ (the 208 files of fixtures/holdout/indoor-floors.txt)
# and OUT/fabric/<class>/ (the held-out fabric classes of mosts::train::realsets::FABRIC_HOLDOUT)
# as symbolic links; nothing is copied.
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
src="${1:-$repo/../shared/textures}"
out="${2:-$repo/target/real-holdout}"
[ -d "$src/indoor-floors" ] || { echo "link-real-holdout: $src/indoor-floors is missing" >&2; exit 1; }
rm -rf "$out"
mkdir -p "$out/floors" "$out/fabric"
n=0
while IFS= read -r f; do
    [ -z "$f" ] && continue
    [ -f "$src/indoor-floors/$f" ] || { echo "link-real-holdout: listed file $src/indoor-floors/$f is missing" >&2; exit 1; }
    mkdir -p "$out/floors/$(dirname "$f")"
    ln -s "$(cd "$src/indoor-floors/$(dirname "$f")" && pwd)/$(basename "$f")" "$out/floors/$f"
    n=$((n + 1))
done < "$repo/fixtures/holdout/indoor-floors.txt"
for c in houndstooth paisley zebra; do
    ln -s "$(cd "$src/fabric-patterns/$c" && pwd)" "$out/fabric/$c"
done
echo "link-real-holdout: $n floor photos in $out/floors, 3 fabric classes in $out/fabric"
