#!/usr/bin/env python3
"""How `hqimage procam` fares on captures from a simulator that is not ours.

`procam::reformation` (eq 5.1) makes the captures of `cargo xtask tables`; this script
makes them independently with numpy and OpenCV, with choices that model differs in:
the display is a photograph (area down-sampled to 104 x 80 projector pixels), each
projector cell is supersampled 12 x 12 with its lit aperture a square of side `fill`
whose corners may be rounded (`corner`: radius as a share of the half side), the
projector defocus is a Gaussian on the projector plane, the projector plane is mapped
to a 480 x 360 camera through a homography (`cv2.warpPerspective` onto a grid
supersampled 4 x 4, then area averaging per camera pixel), then scene gain, ambient
light, camera blur, an optional gamma response, noise and 8-bit rounding. The ideal
capture (eq 5.2) lights every cell whole, without defocus, blur or noise.

Each capture goes through the CLI contract (`hqimage procam CAP --out R --centers
C.csv --json`) and is scored: detection (true centres at least 8 px inside matched by
a located one within 2 px), centre RMSE (camera px), index consistency (share of
matched centres with the modal index offset), and RMSE (0..255) against the ideal
capture inside the projector's footprint (eroded by 8 px) of the capture, of a
Gaussian low-pass (0.4 periods), and of the restoration; "affine" is the
restoration's RMSE after the best gain and offset, which separates a brightness
error (an unobservable fill factor under defocus) from the rest.

    HQ_PEER_PYTHON=/path/to/python-with-numpy-scipy-and-opencv
    cargo build --release -p hqimage-cli
    $HQ_PEER_PYTHON xtask/studies/procam_opencv.py [CASE...]

The displays are the five photograph crops of `psf_photos.py` (from crates of
Cargo.lock, present in the cargo registry after `cargo fetch`).
"""
import csv
import math
import os
import subprocess
import sys
import tempfile

import cv2
import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import psf_photos  # noqa: E402  (the photographs and their loader)

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BIN = os.path.join(ROOT, "target", "release", "hqimage")
PW, PH = 104, 80  # projector pixels
CW, CH = 480, 360  # camera pixels
SS, CS = 12, 4  # supersampling per projector pixel side, per camera pixel side
MARGIN = 8

# name: parameters different from the defaults of `capture`
CASES = {
    "focus": dict(),
    "defocus": dict(pblur=1.2),
    "rounded": dict(corner=0.6, fill=0.8),
    "gaps": dict(fill=0.55),
    "tilt": dict(tilt=(0.002, -0.0015)),
    "gamma": dict(gamma=2.2),
    "dim": dict(gain=0.35, noise=3.0, cblur=0.5),
    "pitch3.5": dict(pitch=3.5, angle=-0.3),
    "pitch7": dict(pitch=7.0, angle=0.5),
}


def aperture(fill, corner):
    """The lit part of one cell on the SS x SS grid: a square of side `fill` (cell
    units) with corners rounded to radius `corner * fill / 2`."""
    u = (np.arange(SS) + 0.5) / SS - 0.5
    x, y = np.meshgrid(u, u)
    h = fill / 2
    r = corner * h
    dx = np.maximum(np.abs(x) - (h - r), 0)
    dy = np.maximum(np.abs(y) - (h - r), 0)
    lit = (np.abs(x) <= h) & (np.abs(y) <= h) & (dx * dx + dy * dy <= r * r + 1e-12)
    return lit.astype(np.float32)


def homography(pitch, angle, tilt, offset):
    """Projector pixel coordinates (centres at integers) -> camera pixel coordinates."""
    c, s = math.cos(angle), math.sin(angle)
    h = np.array([[pitch * c, -pitch * s, offset[0]], [pitch * s, pitch * c, offset[1]], [0, 0, 1.0]])
    t = np.array([[1, 0, 0], [0, 1, 0], [tilt[0], tilt[1], 1.0]])
    centre = np.array([[1, 0, -PW / 2], [0, 1, -PH / 2], [0, 0, 1.0]])
    return h @ np.linalg.inv(centre) @ t @ centre


def to_camera(plane, h, blur_camera_px, pitch):
    """A supersampled projector-plane image through `h` onto the camera grid."""
    # sample a of an n-times supersampled grid sits at pixel coordinate (a + 0.5) / n - 0.5
    ap = np.array([[SS, 0, SS / 2 - 0.5], [0, SS, SS / 2 - 0.5], [0, 0, 1.0]])
    ac = np.array([[CS, 0, CS / 2 - 0.5], [0, CS, CS / 2 - 0.5], [0, 0, 1.0]])
    if blur_camera_px > 0:
        plane = cv2.GaussianBlur(plane, (0, 0), blur_camera_px / pitch * SS)
    fine = cv2.warpPerspective(plane, ac @ h @ np.linalg.inv(ap), (CW * CS, CH * CS),
                               flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return cv2.resize(fine, (CW, CH), interpolation=cv2.INTER_AREA)


def capture(display, seed, fill=0.7, corner=0.0, pblur=0.5, cblur=0.0, pitch=4.6, angle=0.12,
            tilt=(0, 0), ambient=10.0, gain=0.9, noise=1.0, gamma=1.0):
    """(capture, ideal capture, footprint mask, true centres (x, y), their (i, j))."""
    rng = np.random.default_rng(seed)
    h = homography(pitch, angle, tilt, (40, 30))
    lit = to_camera(np.kron(display, aperture(fill, corner)).astype(np.float32), h, pblur, pitch)
    whole = np.kron(display, np.ones((SS, SS))).astype(np.float32)
    ideal = to_camera(whole, h, 0.0, pitch)
    footprint = to_camera(np.ones_like(whole), h, 0.0, pitch) > 0.999

    def camera(v, blur, sigma):
        v = gain * v + ambient
        if blur > 0:
            v = cv2.GaussianBlur(v, (0, 0), blur)
        v = 255 * (np.clip(v, 0, 255) / 255) ** (1 / gamma)
        return v + rng.normal(0, sigma, v.shape) if sigma > 0 else v

    cap = np.clip(np.round(camera(lit, cblur, noise)), 0, 255)
    jj, ii = np.mgrid[0:PH, 0:PW]
    p = h @ np.stack([ii.ravel(), jj.ravel(), np.ones(ii.size)])
    return cap, camera(ideal, 0, 0), footprint, (p[:2] / p[2]).T, np.stack([ii.ravel(), jj.ravel()], 1)


def score(cap, ideal, footprint, true, index, d):
    cp, out, cc = (os.path.join(d, n) for n in ("c.png", "r.png", "c.csv"))
    cv2.imwrite(cp, cap.astype(np.uint8))
    r = subprocess.run([BIN, "procam", cp, "--out", out, "--centers", cc, "--force", "--json"],
                       capture_output=True, text=True)
    if r.returncode != 0:
        return None
    rest = cv2.imread(out, cv2.IMREAD_GRAYSCALE).astype(np.float64)
    with open(cc) as fh:
        rows = list(csv.DictReader(fh))
    found = np.array([[float(q["x"]), float(q["y"])] for q in rows])
    found_index = np.array([[int(q["i"]), int(q["j"])] for q in rows])
    inner = ((true[:, 0] >= MARGIN) & (true[:, 0] <= CW - 1 - MARGIN)
             & (true[:, 1] >= MARGIN) & (true[:, 1] <= CH - 1 - MARGIN))
    dist, k = cKDTree(found).query(true[inner])
    m = dist < 2
    offsets = found_index[k[m]] - index[inner][m]
    _, counts = np.unique(offsets, axis=0, return_counts=True)
    mask = cv2.erode(footprint.astype(np.uint8), np.ones((2 * MARGIN + 1,) * 2, np.uint8)) > 0
    period = np.median(np.linalg.norm(np.diff(true.reshape(PH, PW, 2), axis=1), axis=2))

    def eps(img):
        return math.sqrt(np.mean((img[mask] - ideal[mask]) ** 2))

    a = np.stack([rest[mask], np.ones(mask.sum())], 1)
    coef = np.linalg.lstsq(a, ideal[mask], rcond=None)[0]
    return {
        "detection": m.mean(),
        "rmse": math.sqrt(np.mean(dist[m] ** 2)) if m.any() else float("nan"),
        "index": counts.max() / max(m.sum(), 1),
        "captured": eps(cap),
        "low-pass": eps(cv2.GaussianBlur(cap, (0, 0), 0.4 * period)),
        "procam": eps(rest),
        "affine": math.sqrt(np.mean((a @ coef - ideal[mask]) ** 2)),
    }


def main():
    if not os.path.exists(BIN):
        sys.exit(f"{BIN} missing: cargo build --release -p hqimage-cli")
    cases = sys.argv[1:] or list(CASES)
    unknown = [c for c in cases if c not in CASES]
    if unknown:
        sys.exit(f"unknown case(s) {unknown}; known: {', '.join(CASES)}")
    displays = []
    for name, path, factor, origin in psf_photos.default_photos():
        photo = psf_photos.load(path, factor, origin)
        displays.append((name, np.clip(cv2.resize(photo, (PW, PH), interpolation=cv2.INTER_AREA), 0, 255)))
    keys = ["detection", "rmse", "index", "captured", "low-pass", "procam", "affine"]
    summary = {}
    with tempfile.TemporaryDirectory() as d:
        for seed, (name, display) in enumerate(displays):
            for case in cases:
                s = score(*capture(display, seed, **CASES[case]), d)
                if s is None:
                    print(f"{name} {case}: procam failed", flush=True)
                    summary.setdefault(case, []).append(None)
                    continue
                summary.setdefault(case, []).append(s)
                print(f"{name} {case}: " + "  ".join(f"{k} {s[k]:.3f}" for k in keys), flush=True)
    print("\nmean over the displays:\n")
    print("| case | failed | " + " | ".join(keys) + " |")
    print("|---|---|" + "---|" * len(keys))
    for case in cases:
        ok = [s for s in summary[case] if s is not None]
        means = [np.mean([s[k] for s in ok]) if ok else float("nan") for k in keys]
        print(f"| {case} | {len(summary[case]) - len(ok)} | " + " | ".join(f"{v:.3f}" for v in means) + " |")
    ratios = [s["procam"] / s["captured"] for c in cases for s in summary[c] if s is not None]
    print(f"\ngeometric-mean eps procam / eps captured: {math.exp(np.mean(np.log(ratios))):.4f} over {len(ratios)} captures")


if __name__ == "__main__":
    main()
