#!/usr/bin/env python3
"""Registration accuracy of hqimage and of peer tools on the same pairs.

Runs every pair of a registration manifest (`cargo xtask datasets`:
datasets/generated/registration/manifest.json, x_mov = H x_ref) through

* `hqimage register REF MOV --model M --method phase --json` (the CLI contract, as an
  outside script calls it), and the same with `--method ransac` (our corner features +
  RANSAC, the peer of OpenCV's SIFT + RANSAC),
* OpenCV `findTransformECC` (identity start, Gaussian pre-filter 5, 200 iterations or an
  update below 1e-6) and `findTransformECCMultiScale` where the OpenCV build has it,
  with `MOTION_HOMOGRAPHY` for projective pairs and `MOTION_AFFINE` otherwise (OpenCV
  has no similarity motion: its Euclidean one has no scale),
* OpenCV SIFT features + RANSAC (`estimateAffinePartial2D` for similarity pairs,
  `estimateAffine2D` for affine ones, `findHomography` for projective ones; Lowe's
  ratio test 0.75, reprojection threshold 3 px; keypoints moved by SIFT_OFFSET onto the
  pixel-centre convention),
* scikit-image `phase_cross_correlation` (translation only, upsample factor 100), the
  usual sub-pixel phase correlation: it cannot represent the rotation and scale of these
  pairs and is listed to show what a translation-only tool gives on them,

The `noise` and `projective` pairs are also re-rendered by independent code, so that no
tool is helped by our own warp's interpolation: the moving image made again from the
reference with the same matrix by OpenCV's `warpPerspective` (bicubic) and by scipy's
cubic-spline `map_coordinates` (reflected borders), with fresh white noise of the pair's
sigma and 8-bit rounding. (The reference's own noise then moves with the scene, so these
pairs are easier than the originals at the same sigma.) Last, the capture range: the
references of the `noise` set's affine pairs at sigma 1 under large similarity motions
(LARGE_MOTIONS: shifts, rotations up to 180°, scales 0.75–1.33), rendered by scipy's
spline with fresh noise; every tool is asked for a similarity (ECC: affine). And
photographs (PHOTO_CLASSES): 256 x 256 crops of the test photographs that
xtask/studies/psf_photos.py uses (in the cargo registry after `cargo fetch`), the moving
image the same window of the photograph under a random transform (so real content
fills what the reference does not see), independent noise on both images.

It prints a markdown table: per set and model, `median / mean` eps_ms (eq 3.19, pixels),
failures (an error or no estimate) and silent wrong answers (eps_ms > 1 px) in
brackets, and the median wall time per pair (for hqimage, one process per pair: start,
PNG decoding and JSON output included).

OpenCV and scikit-image are not dependencies of the project: install them in a scratch
environment to measure,

    python3 -m venv /tmp/cvenv
    /tmp/cvenv/bin/pip install opencv-python-headless scikit-image scipy numpy
    HQ_PEER_PYTHON=/tmp/cvenv/bin/python cargo xtask peers

Usage: registration_peers.py MANIFEST HQIMAGE [PER_PAIR.json]
(the optional third argument receives every pair's eps_ms per tool, null = failure)
"""

import json
import pathlib
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np
from opencv_ecc import eps_ms  # same directory

CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 200, 1e-6)
# An estimate further than this from the truth (mean over the image, pixels) is wrong.
WRONG_PX = 1.0
RATIO = 0.75
RANSAC_PX = 3.0
# OpenCV's SIFT keypoints sit this far (px, both axes) from the pixel-centre convention
# (measured once with a scratch check: a pair rotated 180 degrees about the centre gave
# eps_ms 0.71 px as they come, 0.004 px with this removed); removed so that the peer is
# not penalised.
SIFT_OFFSET = 0.25
# Sets re-rendered by OpenCV's warp, and the seed of their noise.
RERENDERED = ("noise", "projective")
SEED = 2026


def load(path):
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise RuntimeError(f"cannot read {path}")
    if img.dtype == np.uint16:
        return img.astype(np.float32) / 257.0
    return img.astype(np.float32)


def hqimage(binary, method):
    def run(pair, ref_path, mov_path, _ref, _mov):
        out = subprocess.run(
            [binary, "register", str(ref_path), str(mov_path), "--model", pair["model"],
             "--method", method, "--json"],
            capture_output=True, text=True, check=False,
        )
        if out.returncode != 0:
            return None
        return np.array(json.loads(out.stdout)["matrix"])

    return run


def ecc(multiscale):
    def run(pair, _rp, _mp, ref, mov):
        motion = cv2.MOTION_HOMOGRAPHY if pair["model"] == "projective" else cv2.MOTION_AFFINE
        init = np.eye(3, 3, dtype=np.float32) if motion == cv2.MOTION_HOMOGRAPHY else np.eye(2, 3, dtype=np.float32)
        try:
            if multiscale:
                p = cv2.ECCParameters()
                p.motionType = motion
                p.criteria = CRITERIA
                _, w = cv2.findTransformECCMultiScale(ref, mov, init, p)
            else:
                _, w = cv2.findTransformECC(ref, mov, init, motion, CRITERIA, None, 5)
        except cv2.error:
            return None
        return w if w.shape == (3, 3) else np.vstack([w, [0.0, 0.0, 1.0]])

    return run


SIFT = cv2.SIFT_create()
MATCHER = cv2.BFMatcher(cv2.NORM_L2)


def sift_ransac(pair, _rp, _mp, ref, mov):
    r8, m8 = (np.clip(i, 0, 255).astype(np.uint8) for i in (ref, mov))
    kr, dr = SIFT.detectAndCompute(r8, None)
    km, dm = SIFT.detectAndCompute(m8, None)
    if dr is None or dm is None or len(kr) < 4 or len(km) < 4:
        return None
    good = [m for m, n in MATCHER.knnMatch(dr, dm, k=2) if m.distance < RATIO * n.distance]
    if len(good) < 4:
        return None
    src = np.float32([kr[m.queryIdx].pt for m in good]) - SIFT_OFFSET
    dst = np.float32([km[m.trainIdx].pt for m in good]) - SIFT_OFFSET
    if pair["model"] == "projective":
        h, _ = cv2.findHomography(src, dst, cv2.RANSAC, RANSAC_PX)
        return h
    fit = cv2.estimateAffinePartial2D if pair["model"] == "similarity" else cv2.estimateAffine2D
    a, _ = fit(src, dst, method=cv2.RANSAC, ransacReprojThreshold=RANSAC_PX)
    return None if a is None else np.vstack([a, [0.0, 0.0, 1.0]])


def skimage_phase(_pair, _rp, _mp, ref, mov):
    from skimage.registration import phase_cross_correlation

    shift, _, _ = phase_cross_correlation(ref, mov, upsample_factor=100)
    # `shift` moves the moving image onto the reference: x_mov = x_ref - shift
    return np.array([[1.0, 0.0, -shift[1]], [0.0, 1.0, -shift[0]], [0.0, 0.0, 1.0]])


def warp_opencv(ref, h):
    """OpenCV's bicubic warp (its kernel a = -0.75), reflected border."""
    return cv2.warpPerspective(ref, h, (ref.shape[1], ref.shape[0]), flags=cv2.INTER_CUBIC,
                               borderMode=cv2.BORDER_REFLECT)


def warp_spline(img, h, shape=None, origin=(0, 0), mode="reflect", cval=0.0):
    """scipy's cubic-spline interpolation of `img` at x_ref = H^-1 x_mov on a grid of
    `shape` (default `img`'s) whose pixel (0, 0) is `img`'s pixel `origin` (row, col)."""
    from scipy.ndimage import map_coordinates

    shape = img.shape if shape is None else shape
    ys, xs = np.mgrid[0 : shape[0], 0 : shape[1]]
    q = np.linalg.inv(h) @ np.stack([xs.ravel(), ys.ravel(), np.ones(xs.size)])
    coords = np.stack([q[1] / q[2] + origin[0], q[0] / q[2] + origin[1]])
    return map_coordinates(img, coords, order=3, mode=mode, cval=cval).reshape(shape)


def noisy_8bit(img, rng, sigma):
    """`img` with white noise of `sigma`, rounded and clipped to 8 bits."""
    return np.clip(np.round(img + rng.normal(0.0, sigma, img.shape)), 0, 255).astype(np.uint8)


def about_centre(m, shape):
    """`m` (3x3, about the origin) conjugated to act about the centre of `shape`."""
    t, ti = np.eye(3), np.eye(3)
    t[:2, 2] = ((shape[1] - 1) / 2.0, (shape[0] - 1) / 2.0)
    ti[:2, 2] = -t[:2, 2]
    h = t @ m @ ti
    return h / h[2, 2]


# Independent re-renderings of the RERENDERED sets: (name suffix, warp).
RENDERERS = (("OpenCV warp", warp_opencv), ("scipy spline warp", warp_spline))


def rerender(pairs, root, out_dir):
    """The RERENDERED pairs with the moving image warped again by each renderer."""
    rng = np.random.default_rng(SEED)
    extra = []
    for suffix, warp in RENDERERS:
        for p in pairs:
            if p["set"] not in RERENDERED:
                continue
            ref = load(root / p["reference"])
            mov = warp(ref, np.array(p["matrix"]))
            sigma = (p.get("degradation") or {}).get("noise_sigma") or 0.0
            path = out_dir / f"{p['id']}_{len(extra)}.png"
            cv2.imwrite(str(path), noisy_8bit(mov, rng, sigma))
            extra.append({**p, "set": f"{p['set']} ({suffix})", "reference": str(root / p["reference"]),
                          "moving": str(path)})
    return extra


# Large-motion classes: (label, rotation deg, scale, shift px), similarity about the
# image centre, applied to the references of the `noise` set's affine pairs at sigma 1.
LARGE_MOTIONS = (
    ("shift 32 px", 0.0, 1.0, 32.0),
    ("rotation 30°", 30.0, 1.0, 0.0),
    ("rotation 90°", 90.0, 1.0, 0.0),
    ("rotation 180°", 180.0, 1.0, 0.0),
    ("scale 0.75", 0.0, 0.75, 0.0),
    ("scale 1.33", 0.0, 1.33, 0.0),
    ("rotation 20°, scale 1.2, shift 16 px", 20.0, 1.2, 16.0),
)
LARGE_MOTION_SIGMA = 1.0


def similarity_about_centre(shape, rot_deg, scale, shift):
    r = np.deg2rad(rot_deg)
    c, s = scale * np.cos(r), scale * np.sin(r)
    return about_centre(np.array([[c, -s, shift], [s, c, -0.5 * shift], [0.0, 0.0, 1.0]]), shape)


def large_motion(pairs, root, out_dir):
    """Pairs beyond the sets' small motions, rendered with scipy's spline; the area the
    reference does not cover is filled with its mean grey (no content there)."""
    rng = np.random.default_rng(SEED + 1)
    refs = [p for p in pairs if p["set"] == "noise" and p["model"] == "affine"
            and (p.get("degradation") or {}).get("noise_sigma") == LARGE_MOTION_SIGMA]
    extra = []
    for label, rot, scale, shift in LARGE_MOTIONS:
        for p in refs:
            ref = load(root / p["reference"])
            h = similarity_about_centre(ref.shape, rot, scale, shift)
            mov = warp_spline(ref, h, mode="constant", cval=float(ref.mean()))
            path = out_dir / f"large_{len(extra)}.png"
            cv2.imwrite(str(path), noisy_8bit(mov, rng, LARGE_MOTION_SIGMA))
            extra.append({"id": f"{p['id']}-large{len(extra)}", "set": f"large motion: {label}",
                          "model": "similarity", "reference": str(root / p["reference"]),
                          "moving": str(path), "matrix": h.tolist(),
                          "degradation": {"noise_sigma": LARGE_MOTION_SIGMA}})
    return extra


# Photographs (the crates' test photographs of xtask/studies/psf_photos.py): classes of
# (label, model, rotation deg, scale range, shear, shift px, perspective 1/px, noise
# sigmas), drawn uniformly within +- the ranges about the crop centre; PHOTO_PAIRS
# pairs per photograph, class and sigma.
PHOTO_CLASSES = (
    ("photos: affine", "affine", 6.0, (0.93, 1.07), 0.05, 6.0, 0.0, (1.0, 3.0)),
    ("photos: projective", "projective", 6.0, (0.93, 1.07), 0.05, 6.0, 1e-4, (1.0,)),
    ("photos: large similarity", "similarity", 30.0, (0.8, 1.25), 0.0, 20.0, 0.0, (1.0,)),
)
PHOTO_PAIRS = 4
PHOTO_SIDE = 256
# Crops keep this much of the photograph around them, px, so that the moving image
# shows real content where the reference does not reach.
PHOTO_MARGIN = 96


def random_transform(rng, side, rot, scale, shear, shift, persp):
    th = np.deg2rad(rng.uniform(-rot, rot))
    s = rng.uniform(*scale)
    sh = rng.uniform(-shear, shear)
    a = s * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]) @ np.array([[1.0, sh], [0.0, 1.0]])
    p = np.array([[a[0, 0], a[0, 1], rng.uniform(-shift, shift)],
                  [a[1, 0], a[1, 1], rng.uniform(-shift, shift)],
                  [rng.uniform(-persp, persp), rng.uniform(-persp, persp), 1.0]])
    return about_centre(p, (side, side))


def photo_pairs(out_dir):
    """Pairs cut from photographs: the reference a crop, the moving image the same
    window of the photograph warped by a random transform (scipy's cubic spline), each
    with its own noise. Empty when the photographs are not in the cargo registry."""
    studies = pathlib.Path(__file__).resolve().parents[1] / "studies"
    sys.path.insert(0, str(studies))
    try:
        from psf_photos import default_photos
        photos = default_photos()
    except SystemExit:
        print("photographs not in the cargo registry (`cargo fetch`): photo sets skipped", file=sys.stderr)
        return []
    rng = np.random.default_rng(SEED + 2)
    side = PHOTO_SIDE
    extra = []
    for name, path, factor, origin in photos:
        img = cv2.imread(path, cv2.IMREAD_GRAYSCALE).astype(np.float64)
        if factor > 1:
            img = cv2.resize(img, (img.shape[1] // factor, img.shape[0] // factor), interpolation=cv2.INTER_AREA)
        oy = int(np.clip(origin[0], PHOTO_MARGIN, img.shape[0] - side - PHOTO_MARGIN))
        ox = int(np.clip(origin[1], PHOTO_MARGIN, img.shape[1] - side - PHOTO_MARGIN))
        for label, model, rot, scale, shear, shift, persp, sigmas in PHOTO_CLASSES:
            for sigma in sigmas:
                for k in range(PHOTO_PAIRS):
                    h = random_transform(rng, side, rot, scale, shear, shift, persp)
                    mov = warp_spline(img, h, (side, side), (oy, ox))
                    ref = img[oy:oy + side, ox:ox + side]
                    paths = []
                    for tag, im in (("ref", ref), ("mov", mov)):
                        path_out = out_dir / f"photo_{len(extra)}_{tag}.png"
                        cv2.imwrite(str(path_out), noisy_8bit(im, rng, sigma))
                        paths.append(str(path_out))
                    extra.append({"id": f"{name}-{len(extra)}", "set": label, "model": model,
                                  "reference": paths[0], "moving": paths[1], "matrix": h.tolist(),
                                  "degradation": {"noise_sigma": sigma}})
    return extra


def main():
    manifest_path, binary = pathlib.Path(sys.argv[1]), sys.argv[2]
    root = manifest_path.parent
    pairs = json.loads(manifest_path.read_text())["pairs"]
    tmp = tempfile.TemporaryDirectory(prefix="hq-peers-")
    out_dir = pathlib.Path(tmp.name)
    pairs = pairs + rerender(pairs, root, out_dir) + large_motion(pairs, root, out_dir) + photo_pairs(out_dir)
    tools = [("hqimage phase", hqimage(binary, "phase")), ("hqimage ransac", hqimage(binary, "ransac")),
             ("OpenCV ECC", ecc(False))]
    if hasattr(cv2, "findTransformECCMultiScale"):
        tools.append(("OpenCV ECC multi-scale", ecc(True)))
    tools += [("OpenCV SIFT + RANSAC", sift_ransac), ("scikit-image phase correlation", skimage_phase)]
    cv2.setNumThreads(cv2.getNumberOfCPUs())
    sets = list(dict.fromkeys((p["set"], p["model"]) for p in pairs))  # manifest order
    # per pair: {tool: eps_ms or None}, {tool: ms}
    eps, times = [], []
    t_start = time.perf_counter()
    for p in pairs:
        rp, mp = root / p["reference"], root / p["moving"]
        ref, mov = load(rp), load(mp)
        truth = np.array(p["matrix"])
        eps.append({})
        times.append({})
        for name, fn in tools:
            t0 = time.perf_counter()
            try:
                h = fn(p, rp, mp, ref, mov)
            except Exception:  # noqa: BLE001 - any peer failure counts as a failure
                h = None
            times[-1][name] = (time.perf_counter() - t0) * 1e3
            ok = h is not None and np.all(np.isfinite(h))
            eps[-1][name] = eps_ms(h, truth, ref.shape) if ok else None
    elapsed = time.perf_counter() - t_start
    if len(sys.argv) > 3:
        per_pair = {f"{p['set']}/{p['id']}": e for p, e in zip(pairs, eps)}
        pathlib.Path(sys.argv[3]).write_text(json.dumps(per_pair, indent=1))

    def select(keep):
        """The per-pair results of the pairs `keep` accepts."""
        return [e for p, e in zip(pairs, eps) if keep(p)]

    print("| set | model | pairs | " + " | ".join(t for t, _ in tools) + " |")
    print("|---|---|---|" + "---|" * len(tools))
    for s, model in sets:
        rows = select(lambda p: (p["set"], p["model"]) == (s, model))
        cells = []
        for t, _ in tools:
            r = [e[t] for e in rows]
            good = [e for e in r if e is not None]
            fails = len(r) - len(good)
            wrong = sum(e > WRONG_PX for e in good)
            cell = f"{np.median(good):.4f} / {np.mean(good):.4f}" if good else "–"
            if fails:
                cell += f" ({fails} fail)"
            if wrong:
                cell += f" ({wrong} WRONG)"
            cells.append(cell)
        print(f"| {s} | {model} | {len(rows)} | " + " | ".join(cells) + " |")
    print()
    # the noise sets by sigma (affine and similarity pooled), medians only
    by_sigma = [t for t, _ in tools if "scikit" not in t]
    print("Median eps_ms of the noise sets by noise sigma (affine and similarity pairs pooled):")
    print()
    print("| set | σ | pairs | " + " | ".join(by_sigma) + " |")
    print("|---|---|---|" + "---|" * len(by_sigma))
    noise_sets = [s for s in dict.fromkeys(s for s, _ in sets) if s.startswith("noise")]
    for s in noise_sets:
        sigmas = sorted({p["degradation"]["noise_sigma"] for p in pairs if p["set"] == s})
        for sg in sigmas:
            rows = select(lambda p: p["set"] == s and p["model"] in ("affine", "similarity")
                          and p["degradation"]["noise_sigma"] == sg)
            cells = []
            for t in by_sigma:
                good = [e[t] for e in rows if e[t] is not None]
                cells.append(f"{np.median(good):.4f}" if good else "–")
            print(f"| {s} | {sg:g} | {len(rows)} | " + " | ".join(cells) + " |")
    print()
    print("Median time per pair (ms): " + ", ".join(
        f"{t} {np.median([x[t] for x in times]):.1f}" for t, _ in tools
    ) + f". {len(pairs)} pairs in {elapsed:.0f} s; OpenCV {cv2.__version__}, "
        f"{cv2.getNumberOfCPUs()} thread(s).")


if __name__ == "__main__":
    main()
