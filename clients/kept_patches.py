"""Do perturbations reach the tokens a policy keeps?  (standard library only)

For each task and seed, renders the first frame clean and under each perturbation
(POST /v1/render), asks the served policy which visual tokens it keeps (POST /v1/act), and
measures per perturbation:

- jaccard: overlap of the kept set with the clean frame's kept set (1 = the same tokens);
- change_kept / change_dropped: mean absolute pixel change (0-255) against the clean frame
  inside the kept patches and inside the dropped ones;
- unchanged_kept: the fraction of kept patches whose mean change is under 1 grey level;
- front_kept: how many of the kept tokens come from the front camera;
- touched: patches per frame whose mean change is at least 4 grey levels (what the
  perturbation visibly reaches), and touched_kept: the share of those the policy keeps,
  pooled over frames (at keep ratio r, a scorer blind to the perturbation keeps about r).

Pruning can only shield a policy from a perturbation that falls on the tokens it drops.

    python3 clients/kept_patches.py --url http://127.0.0.1:8080 --seeds 20 \
        --perturb "light:3;background:3;layout:3" --json kept.json
"""
import argparse
import base64
import json
import os
import struct
import sys
import zlib

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from sieve_client import SieveClient, SieveError  # noqa: E402


def read_png_rgb(data):
    """(width, height, rows) of an 8-bit RGB, non-interlaced PNG (what /v1/render writes)."""
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError("not a PNG")
    i, idat, w, h = 8, b"", None, None
    while i < len(data):
        n, kind = struct.unpack(">I4s", data[i:i + 8])
        body = data[i + 8:i + 8 + n]
        i += 12 + n
        if kind == b"IHDR":
            w, h, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", body)
            if depth != 8 or colour != 2 or interlace != 0:
                raise ValueError("only 8-bit RGB non-interlaced PNGs are read")
        elif kind == b"IDAT":
            idat += body
    raw, bpp = zlib.decompress(idat), 3
    stride, rows, prev, p = w * bpp, [], bytearray(w * bpp), 0
    for _ in range(h):
        f, line = raw[p], bytearray(raw[p + 1:p + 1 + stride])
        p += 1 + stride
        for x in range(stride):
            a = line[x - bpp] if x >= bpp else 0
            b = prev[x]
            c = prev[x - bpp] if x >= bpp else 0
            if f == 1:
                line[x] = (line[x] + a) & 255
            elif f == 2:
                line[x] = (line[x] + b) & 255
            elif f == 3:
                line[x] = (line[x] + (a + b) // 2) & 255
            elif f == 4:
                pa, pb, pc = abs(b - c), abs(a - c), abs(a + b - 2 * c)
                line[x] = (line[x] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
            elif f != 0:
                raise ValueError("bad PNG filter %d" % f)
        rows.append(line)
        prev = line
    return w, h, rows


def patch_change(clean, other, patch):
    """Mean absolute change per patch, row-major (the token order of one camera)."""
    w, h, a = clean
    _, _, b = other
    out = []
    for py in range(0, h, patch):
        for px in range(0, w, patch):
            s = sum(abs(a[y][x] - b[y][x]) for y in range(py, py + patch) for x in range(px * 3, (px + patch) * 3))
            out.append(s / (patch * patch * 3))
    return out


TOUCHED = 4.0  # grey levels: a patch the perturbation visibly reaches


def mean(v):
    return sum(v) / len(v) if v else 0.0


def analyse(client, tasks, seeds, first_seed, perturbations, keep_ratio):
    model = client.model()
    cams = [c["name"] for c in model["cameras"]]
    patch, per_cam = model["tokens"]["patch_size"], model["tokens"]["per_camera"]

    def kept(frame):
        images = {c: base64.b64decode(frame["images"][c]) for c in cams}
        out = client.act(frame["instruction"], images, state=frame["state"], keep_ratio=keep_ratio)
        return set(out["pruning"]["kept_indices"])

    stats = {p: {k: [] for k in ("jaccard", "change_kept", "change_dropped", "unchanged_kept", "front_kept")}
             for p in perturbations}
    touched = {p: [0, 0] for p in perturbations}  # touched patches, and how many of them were kept
    for task in tasks:
        for seed in range(first_seed, first_seed + seeds):
            clean = client.render(task, seed, "none")
            k0 = kept(clean)
            px0 = {c: read_png_rgb(base64.b64decode(clean["images"][c])) for c in cams}
            for p in perturbations:
                frame = clean if p == "none" else client.render(task, seed, p)
                k1 = kept(frame)
                change = []
                for c in cams:
                    change += patch_change(px0[c], read_png_rgb(base64.b64decode(frame["images"][c])), patch)
                kc = [change[i] for i in sorted(k1)]
                dc = [change[i] for i in range(len(change)) if i not in k1]
                s = stats[p]
                s["jaccard"].append(len(k0 & k1) / len(k0 | k1))
                s["change_kept"].append(mean(kc))
                s["change_dropped"].append(mean(dc))
                s["unchanged_kept"].append(sum(1 for v in kc if v < 1.0) / len(kc))
                s["front_kept"].append(sum(1 for i in k1 if i < per_cam))
                hit = [i for i, v in enumerate(change) if v >= TOUCHED]
                touched[p][0] += len(hit)
                touched[p][1] += sum(1 for i in hit if i in k1)
    frames = len(tasks) * seeds
    out = {p: {k: round(mean(v), 3) for k, v in s.items()} for p, s in stats.items()}
    for p, (n, kept_n) in touched.items():
        out[p]["touched"] = round(n / frames, 3)
        out[p]["touched_kept"] = round(kept_n / n, 3) if n else None
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--url", default="http://127.0.0.1:8080")
    ap.add_argument("--suite", default="all", help="a suite of GET /v1/tasks, or tasks joined with commas")
    ap.add_argument("--seeds", type=int, default=20, help="seeds per task")
    ap.add_argument("--first-seed", type=int, default=1000000, help="the first seed (sieve eval's test range)")
    ap.add_argument("--perturb", default="light:3;background:3;layout:3", help="perturbations joined with ';'")
    ap.add_argument("--keep", type=float, default=0.5)
    ap.add_argument("--json", help="write the figures here too")
    a = ap.parse_args()
    if a.seeds < 1:
        ap.error("--seeds must be at least 1")
    client = SieveClient(a.url)
    try:
        suites = client.tasks()["suites"]
        if a.suite == "all":
            tasks = [t for s in suites.values() for t in s]
        else:
            tasks = [t for name in a.suite.split(",") for t in suites.get(name, [name])]
        res = analyse(client, tasks, a.seeds, a.first_seed, [p for p in a.perturb.split(";") if p], a.keep)
    except SieveError as e:
        sys.exit("kept_patches: the server refused: %s" % e)
    except OSError as e:
        sys.exit("kept_patches: cannot reach %s: %s" % (a.url, e))
    text = json.dumps({"tasks": len(tasks), "seeds_per_task": a.seeds, "keep_ratio": a.keep, "perturbations": res},
                      indent=1)
    print(text)
    if a.json:
        tmp = a.json + ".tmp"
        with open(tmp, "w") as f:
            f.write(text + "\n")
        os.replace(tmp, a.json)


if __name__ == "__main__":
    main()
