#!/usr/bin/env bash
# Fetch Debian's `ufoai-textures` (UFO: Alien Invasion game textures, GPL-2+ / CC-BY-3.0 per file,
# see the package's copyright file) and unpack the usable ones as a texture folder for `mosts train`.
#
#   deploy/fetch-ufoai-textures.sh [--out DIR] [--merge-with DIR] [--force]
#
#   --out DIR         where the package and the textures go (default: target/textures under the
#                     repository): DIR/ufoai/<group>/<file> (class folder = the package's tex_* group)
#   --merge-with DIR  also write DIR-plus-ufoai: a folder of symlinks to every class folder of DIR
#                     (e.g. ../shared/textures/ambientcg) and of DIR/ufoai, to train on both at once
#                     (default: ../shared/textures/ambientcg when it exists)
#   --force           unpack again even when DIR/ufoai exists
#
# Needs apt-get (Debian's package registry; no root: `apt-get download`) and python3 (zipfile only).
# Kept: PNG and JPEG colour maps of at least 128 px a side. Dropped, by name: normal, specular, glow
# and quality maps (_nm, _sm, _gm, _mq, _lq, _fx), PNGs with transparency, non-texture groups
# (pictures, lights, animations, signs, shop fronts, terrain overviews) and non-textures (doors,
# windows, posters, clocks, solid colours), and every texture that looks like one of the project's
# held-out evaluation classes (Asphalt, Grass, Snow, Terrazzo, WoodFloor: grass, snow, ice, asphalt,
# street, road, gravel, terrazzo, any wood, ...) so a model trained on it still has unseen
# evaluation classes. 905 of the package's 2,720 files pass (version 2.5-2).
set -euo pipefail

die() { echo "fetch-ufoai-textures: error: $*" >&2; exit 1; }
say() { echo "fetch-ufoai-textures: $*"; }

repo="$(cd "$(dirname "$0")/.." && pwd)"
out="$repo/target/textures"
merge="$repo/../shared/textures/ambientcg"
force=0
while [ $# -gt 0 ]; do
    case "$1" in
        --out) [ $# -ge 2 ] || die "--out needs a directory"; out="$2"; shift 2 ;;
        --merge-with) [ $# -ge 2 ] || die "--merge-with needs a directory"; merge="$2"; shift 2 ;;
        --force) force=1; shift ;;
        -h|--help) sed -n '2,21p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) die "unknown argument '$1' (see --help)" ;;
    esac
done
command -v python3 >/dev/null || die "python3 is needed (zipfile) to unpack the .pk3"
mkdir -p "$out"
out="$(cd "$out" && pwd)"

if [ "$force" = 1 ] || [ ! -d "$out/ufoai" ]; then
    pk3="$out/pkg/usr/share/games/ufoai/base/0textures.pk3"
    if [ ! -f "$pk3" ]; then
        command -v apt-get >/dev/null || die "apt-get is needed to download Debian's ufoai-textures"
        say "downloading ufoai-textures (336 MB) with apt-get download"
        (cd "$out" && apt-get download ufoai-textures) || die "apt-get download ufoai-textures failed"
        deb="$(ls "$out"/ufoai-textures_*_all.deb | head -n 1)"
        command -v dpkg-deb >/dev/null || die "dpkg-deb is needed to unpack $deb"
        dpkg-deb -x "$deb" "$out/pkg" || die "cannot unpack $deb"
        [ -f "$pk3" ] || die "$deb has no 0textures.pk3 (package layout changed?)"
    fi
    rm -rf "$out/ufoai.tmp"
    python3 - "$pk3" "$out/ufoai.tmp" <<'PY'
import collections, os, re, struct, sys, zipfile
SKIP_DIRS = {'tex_pics', 'tex_lights', 'tex_anim', 'tex_common', 'tex_shop', 'tex_streets',
             'tex_buildings_snow', 'tex_terrain'}
SKIP_SUFFIX = re.compile(r'_(nm|sm|gm|mq|lq|fx)$')
SKIP_NAME = re.compile(
    r'grass|snow|ice|arctic|asphalt|terrazzo|wood|parquet|road|street|tarmac|lawn|hedge|'
    r'leaves|flower|jungle|door|^art\d|clock|sign|poster|window|light|lamp|logo|pic|screen|'
    r'monitor|text|font|^c_|gravel|mowed|turf', re.I)
pk3, dst = sys.argv[1], sys.argv[2]
z = zipfile.ZipFile(pk3)
why = collections.Counter()
kept = 0
for n in z.namelist():
    parts = n.split('/')
    if len(parts) != 3 or not re.search(r'\.(png|jpg)$', n, re.I):
        why['not a texture file'] += 1; continue
    d, f = parts[1], parts[2]
    base = f.rsplit('.', 1)[0]
    if d in SKIP_DIRS: why['group'] += 1; continue
    if SKIP_SUFFIX.search(base): why['normal/specular/glow map'] += 1; continue
    if SKIP_NAME.search(base): why['name'] += 1; continue
    b = z.read(n)
    w = h = 0
    if b[:8] == b'\x89PNG\r\n\x1a\n':
        w, h = struct.unpack('>II', b[16:24])
        if b[25] in (4, 6) or b'tRNS' in b[:4096]: why['transparency'] += 1; continue
    else:
        i = 2
        while i + 9 < len(b) and b[i] == 0xFF:
            m = b[i + 1]; seg = struct.unpack('>H', b[i + 2:i + 4])[0]
            if m in (0xC0, 0xC1, 0xC2):
                h, w = struct.unpack('>HH', b[i + 5:i + 9]); break
            i += 2 + seg
    if min(w, h) < 128: why['smaller than 128 px'] += 1; continue
    os.makedirs(os.path.join(dst, d), exist_ok=True)
    with open(os.path.join(dst, d, f), 'wb') as fh:
        fh.write(b)
    kept += 1
print(f"kept {kept} textures; dropped: " + ", ".join(f"{k} {v}" for k, v in sorted(why.items())))
PY
    rm -rf "$out/ufoai"
    mv "$out/ufoai.tmp" "$out/ufoai"
else
    say "$out/ufoai exists (use --force to unpack again)"
fi

if [ -d "$merge" ]; then
    merge="$(cd "$merge" && pwd)"
    m="$out/$(basename "$merge")+ufoai"
    rm -rf "$m"
    mkdir -p "$m"
    for c in "$merge"/*/ "$out"/ufoai/*/; do
        name="$(basename "$c")"
        [ -e "$m/$name" ] && die "class folder '$name' exists in both $merge and $out/ufoai"
        ln -s "${c%/}" "$m/$name"
    done
    say "wrote $m ($(ls "$m" | wc -l) class folders)"
else
    say "no folder to merge with ($merge absent): only $out/ufoai"
fi
say "done: $out/ufoai"
