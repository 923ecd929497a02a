"""The calibration photos `mosts quantize --calibration ROOT --images N` uses: every .jpg, .jpeg
and .png under ROOT sorted by path components, minus the real held-out photos
(`mosts::train::realsets::is_real_holdout`), then N evenly spaced."""
from pathlib import Path

_REPO = Path(__file__).resolve().parent.parent
FABRIC_HOLDOUT = {"houndstooth", "paisley", "zebra"}
AMBIENTCG_HOLDOUT = {"Asphalt", "Grass", "Snow", "Terrazzo", "WoodFloor"}


def _floor_holdout():
    lines = (_REPO / "fixtures/holdout/indoor-floors.txt").read_text().splitlines()
    return {l.strip() for l in lines if l.strip() and not l.startswith("#")}


def is_real_holdout(path: Path, floors=None) -> bool:
    floors = _floor_holdout() if floors is None else floors
    parts = path.parts
    for i, part in enumerate(parts[:-1]):
        cls = parts[i + 1]
        if part == "indoor-floors" and i + 2 < len(parts) and f"{cls}/{parts[i + 2]}" in floors:
            return True
        if part == "fabric-patterns" and cls in FABRIC_HOLDOUT:
            return True
        if part == "ambientcg" and cls in AMBIENTCG_HOLDOUT:
            return True
    return False


def calibration_photos(root: Path, n: int):
    floors = _floor_holdout()
    files = sorted((p for p in Path(root).rglob("*")
                    if p.is_file() and p.suffix.lower() in (".jpg", ".jpeg", ".png")),
                   key=lambda p: p.parts)
    files = [p for p in files
             if not is_real_holdout(p.resolve(), floors) and not is_real_holdout(p, floors)]
    if len(files) > n:
        files = [files[i * len(files) // n] for i in range(n)]
    return files
