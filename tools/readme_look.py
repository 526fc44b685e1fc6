#!/usr/bin/env python3
"""Renders the README's pictures of the skater's look from `odah fit` folders:
docs/img/look_views.png (one instant from the front, back and both sides,
before and after), docs/img/outfits.png (every suit design) and the built-in
body's docs/img/default_body.png (rest pose, arms lowered) and
default_body_posed.png (the fitted instant).

    python3 tools/readme_look.py FIT_DIR [--before OLD_FIT_DIR] [--trial T]
        [--frame F] [--odah target/release/odah] [--out docs/img]

Each view of look_views.png is a 1920x1080 frame of `odah body render
--rink` (35 mm lens at the pelvis' height, 4 m from it): the
skater where the fit puts it on the track, in the hall, its shadow and
reflection on the ice, the camera placement turned by the skater's heading
(the pelvis' direction of travel) so that front, back and sides are the
skater's own; cropped around the pelvis for the page. "Before" is
OLD_FIT_DIR (a fit made before the head was turned to look ahead) drawn with
`--look plain` (the rink, no hall), the look before the appearance work;
without --before it is FIT_DIR in the plain look. The other sheets are
`odah body render` frames without the rink, the skater turned to face the
camera. Needs numpy and Pillow.
"""
import argparse, json, math, os, subprocess, sys, tempfile

try:
    import numpy as np
    from PIL import Image, ImageDraw
except ImportError:
    sys.exit("readme_look.py needs numpy and Pillow: pip install numpy pillow")

VIEWS = ["front", "back", "side", "right"]
LABELS = {"front": "front", "back": "back", "side": "left side", "right": "right side"}
DESIGNS = 6


def heading_deg(fit, trial, frame):
    """The pelvis' direction of travel at the frame, degrees about +y from +z."""
    z = np.load(os.path.join(fit, f"{trial}.npz"))
    transl = z["transl"]
    f = frame if frame is not None else len(transl) // 2
    v = transl[min(f + 5, len(transl) - 1)] - transl[max(f - 5, 0)]
    return math.degrees(math.atan2(v[0], v[2]))


def in_place(fit, trial, frame):
    """The frame's betas, poses and translation as fitted."""
    z = np.load(os.path.join(fit, f"{trial}.npz"))
    f = frame if frame is not None else len(z["poses"]) // 2
    return dict(betas=z["betas"].tolist(), poses=[z["poses"][f].tolist()], transl=[z["transl"][f].tolist()])


def params(fit, trial, frame):
    """The frame's betas, poses and translation, turned to face +z."""
    z = np.load(os.path.join(fit, f"{trial}.npz"))
    poses, transl = z["poses"].copy(), z["transl"]
    f = frame if frame is not None else len(poses) // 2
    heading = math.radians(heading_deg(fit, trial, frame))
    # Root rotation R' = R_y(-heading) R: the pelvis stays where it is.
    r = rot(poses[f, 0])
    c, s = math.cos(-heading), math.sin(-heading)
    ry = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    poses[f, 0] = log(ry @ r)
    return dict(betas=z["betas"].tolist(), poses=[poses[f].tolist()], transl=[transl[f].tolist()])


def rot(w):
    th = np.linalg.norm(w)
    if th < 1e-12:
        return np.eye(3)
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


def log(r):
    th = math.acos(max(-1.0, min(1.0, (np.trace(r) - 1) / 2)))
    if th < 1e-12:
        return [0.0, 0.0, 0.0]
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / (2 * math.sin(th))
    return (w * th).tolist()


def render(odah, p, view, out, extra):
    tmp = out + ".json"
    json.dump(p, open(tmp, "w"))
    subprocess.run([odah, "body", "render", "--params", tmp, "--view", view, "--distance", "4",
                    "--focal", "35", "--width", "1920", "--height", "1080", "--out", out] + extra,
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return Image.open(out).convert("RGB")


def crop_centre(im, w=400, h=560):
    """The skater at the pelvis (the image centre) 4 m from a 35 mm lens:
    about 800 px from the blades to the head, more of it below the pelvis."""
    bh = 960
    bw = bh * w // h
    cx, cy = im.width // 2, im.height // 2
    box = (cx - bw // 2, cy - 430, cx + bw // 2, cy - 430 + bh)
    canvas = Image.new("RGB", (im.width + 2 * bw, im.height + 2 * bh), (255, 255, 255))
    canvas.paste(im, (bw, bh))
    return canvas.crop(tuple(b + o for b, o in zip(box, (bw, bh, bw, bh)))).resize((w, h), Image.LANCZOS)


def crop(im, w=400, h=560):
    a = np.asarray(im).astype(int)
    bg = a[0, 0]
    ys, xs = np.nonzero(np.abs(a - bg).sum(2) > 12)
    cx, cy = (xs.min() + xs.max()) // 2, (ys.min() + ys.max()) // 2
    half_h = int(0.56 * (ys.max() - ys.min())) + 10
    half_w = half_h * w // h
    # Beyond the frame, the background colour (crop would pad with black).
    canvas = Image.new("RGB", (im.width + 4 * half_w, im.height + 4 * half_h), tuple(int(x) for x in bg))
    canvas.paste(im, (2 * half_w, 2 * half_h))
    box = (cx + half_w, cy + half_h, cx + 3 * half_w, cy + 3 * half_h)
    return canvas.crop(box).resize((w, h), Image.LANCZOS)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("fit")
    ap.add_argument("--before")
    ap.add_argument("--trial")
    ap.add_argument("--frame", type=int)
    ap.add_argument("--odah", default="target/release/odah")
    ap.add_argument("--out", default="docs/img")
    a = ap.parse_args()
    fit_json = json.load(open(os.path.join(a.fit, "fit.json")))
    trial = a.trial or fit_json["trials"][0]["trial"]
    tmp = tempfile.mkdtemp(prefix="odah-look-")
    after = params(a.fit, trial, a.frame)
    yaw = ["--rink", "--yaw", f"{heading_deg(a.fit, trial, a.frame):.3f}"]
    rows = [("before: plain look, head as the torso carries it", in_place(a.before or a.fit, trial, a.frame),
             ["--look", "plain"]),
            ("after: the default look, the head looking ahead, in the hall", in_place(a.fit, trial, a.frame), [])]
    w, h = 400, 560
    sheet = Image.new("RGB", (4 * w, 2 * (h + 24)), (255, 255, 255))
    d = ImageDraw.Draw(sheet)
    for r, (title, p, extra) in enumerate(rows):
        y = r * (h + 24)
        d.text((6, y + 5), title, fill=(0, 0, 0))
        for c, v in enumerate(VIEWS):
            im = render(a.odah, p, v, os.path.join(tmp, f"{r}-{v}.png"), extra + yaw)
            sheet.paste(crop_centre(im, w, h), (c * w, y + 24))
            d.text((c * w + 6, y + 28), LABELS[v], fill=(255, 255, 255) if r else (0, 0, 0))
    sheet.save(os.path.join(a.out, "look_views.png"))
    sheet = Image.new("RGB", (DESIGNS * 260, 364 + 24), (255, 255, 255))
    d = ImageDraw.Draw(sheet)
    for k in range(DESIGNS):
        im = render(a.odah, after, "three-quarter", os.path.join(tmp, f"outfit{k}.png"), ["--outfit", str(k)])
        sheet.paste(crop(im, 260, 364), (k * 260, 24))
        d.text((k * 260 + 6, 6), f"--outfit {k}", fill=(0, 0, 0))
    sheet.save(os.path.join(a.out, "outfits.png"))
    nj = len(after["poses"][0])
    rest = [[0.0, 0.0, 0.0] for _ in range(nj)]
    rest[16], rest[17] = [0.0, 0.0, -1.1], [0.0, 0.0, 1.1]  # SMPL's shoulders: arms down
    rest_params = dict(betas=[], poses=[rest], transl=[[0.0, 0.0, 0.0]])
    for name, p, views in [("default_body.png", rest_params, ["front", "side"]),
                           ("default_body_posed.png", after, ["side", "three-quarter"])]:
        sheet = Image.new("RGB", (1200, 600), (255, 255, 255))
        for c, v in enumerate(views):
            im = render(a.odah, p, v, os.path.join(tmp, f"{name}-{v}.png"), [])
            sheet.paste(crop(im, 600, 600), (600 * c, 0))
        sheet.save(os.path.join(a.out, name))
    print(f"wrote {a.out}/look_views.png, outfits.png, default_body.png and default_body_posed.png ({trial})")


if __name__ == "__main__":
    main()
