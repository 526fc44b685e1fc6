#!/usr/bin/env python3
"""Renders the README's stage-3 pictures from an `odah fit` folder:
docs/img/setups.png (one frame of every view of the four camera set-ups) and
docs/img/contact_sheet.png (twelve frames of one video).

    python3 tools/readme_pictures.py FIT_DIR [--odah target/release/odah] [--rig 3]

Needs Pillow (pip install pillow). Each picture is downscaled from the
1920x1080 renders.
"""
import argparse, json, os, subprocess, sys, tempfile

try:
    from PIL import Image, ImageDraw
except ImportError:
    sys.exit("readme_pictures.py needs Pillow: pip install pillow")

NAMES = ["1: two horizontal side views", "2: two oblique side views",
         "3: front & side views", "4: four oblique side views"]


def run(cmd):
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("fit")
    ap.add_argument("--odah", default="target/release/odah")
    ap.add_argument("--rig", type=int, default=3)
    ap.add_argument("--out", default="docs/img")
    a = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="odah-pictures-")
    run([a.odah, "cameras", "--fit", a.fit, "--out", os.path.join(tmp, "cams")])
    trial = sorted(os.listdir(os.path.join(tmp, "cams")))[0]
    if trial == "pixel_errors.tsv":
        trial = sorted(os.listdir(os.path.join(tmp, "cams")))[1]
    tw, th = 480, 270
    rows = []
    for s in range(1, 5):
        cams = json.load(open(os.path.join(tmp, "cams", trial, f"setup{s}", f"rig{a.rig:02d}", "cameras.json")))
        f0, f1 = cams["frames"]
        mid = (f0 + f1) // 2
        out = os.path.join(tmp, f"r{s}")
        run([a.odah, "render", "--fit", a.fit, "--setup", str(s), "--rig", str(a.rig),
             "--frames", f"{mid}..{mid + 1}", "--outputs", "png", "--out", out])
        views = []
        for c in cams["cameras"]:
            im = Image.open(os.path.join(out, trial, f"setup{s}", f"rig{a.rig:02d}", c["name"], f"{mid:05d}.png"))
            views.append((c["name"], im.resize((tw, th), Image.LANCZOS)))
        rows.append((NAMES[s - 1], views))
    sheet = Image.new("RGB", (4 * tw, 4 * (th + 24)), (255, 255, 255))
    d = ImageDraw.Draw(sheet)
    for r, (name, views) in enumerate(rows):
        y = r * (th + 24)
        d.text((6, y + 5), f"set-up {name}", fill=(0, 0, 0))
        for c, (vn, im) in enumerate(views):
            sheet.paste(im, (c * tw, y + 24))
            d.text((c * tw + 6, y + 28), vn, fill=(0, 0, 0))
    sheet.save(os.path.join(a.out, "setups.png"))
    # Contact sheet: twelve frames of set-up 1's left view.
    cams = json.load(open(os.path.join(tmp, "cams", trial, "setup1", f"rig{a.rig:02d}", "cameras.json")))
    f0, f1 = cams["frames"]
    out = os.path.join(tmp, "video")
    run([a.odah, "render", "--fit", a.fit, "--setup", "1", "--rig", str(a.rig), "--frames", f"{f0}..{f1}",
         "--outputs", "png", "--out", out])
    step = max(1, (f1 - f0) // 12)
    frames = list(range(f0, f1, step))[:12]
    cs = Image.new("RGB", (4 * tw, 3 * th), (255, 255, 255))
    d = ImageDraw.Draw(cs)
    for i, f in enumerate(frames):
        im = Image.open(os.path.join(out, trial, "setup1", f"rig{a.rig:02d}", "L", f"{f:05d}.png"))
        x, y = (i % 4) * tw, (i // 4) * th
        cs.paste(im.resize((tw, th), Image.LANCZOS), (x, y))
        d.text((x + 6, y + 6), f"frame {f}", fill=(0, 0, 0))
    cs.save(os.path.join(a.out, "contact_sheet.png"))
    print(f"wrote {a.out}/setups.png and {a.out}/contact_sheet.png ({trial}, rig {a.rig})")


if __name__ == "__main__":
    main()
