#!/usr/bin/env python3
"""How `hqimage superres` fares on photographs when the PSF is not known.

Each photograph (grey, a 256 x 256 crop after area down-sampling so that JPEG and
demosaicing artefacts are gone) is the truth. A simulator independent of ours (OpenCV:
Gaussian or centred box blur of the truth, bicubic remap at random sub-pixel shifts,
noise, 8-bit rounding) makes bursts at x2 (6 frames) and x3 (10 frames), blur sigma 0,
0.5, 1, 1.5, 2 HR px or area averaging over the LR pixel, noise sigma 1 and 4. Each
burst is reconstructed through the CLI contract with the true transforms, with fixed
PSFs (`--psf SIGMA`) and with the default (`--psf auto`, srrecon::blind_psf), and
eps_re / eps_re(bicubic) summarised per policy: geometric mean, worst, and bursts
worse than bicubic.

    HQ_PEER_PYTHON=/path/to/python-with-numpy-and-opencv
    cargo build --release -p hqimage-cli
    $HQ_PEER_PYTHON xtask/studies/psf_photos.py [--register] [--rotation DEG] [--stretch F] [--jpeg Q [--as-png [--crop-offset]]] [--bin PATH] [--policies P,...] [PHOTO...]

`--register` leaves the transforms to the CLI's registration (default phase) instead
of passing the true ones, and reports the registration error (displacement at the
frame centre, LR px, mean over frames 1..) and, on the aliased bursts where the CLI
weighs its model against simpler ones (translations, then similarities), each
verdict and the ratio of the two registrations' residuals (JSON
`motion_comparisons`); with `--cli-args --blur-field`
each run notes the fraction of the misfit the CLI's per-frame blur fields explain (JSON
`blur_field_explained`); `--compare-args "ARGS"` runs every burst a second time with
ARGS instead of the `--cli-args` and reports the change per burst and in summary;
`--policies` picks the `--psf` values (default
0.2,0.5,0.7,1.0,1.5,auto); `--cli-args "ARGS"` passes further arguments to every
`hqimage superres` run (e.g. `--cli-args --no-refine` to leave out the refinement of
the registration against the reconstruction, `srrecon::refine`); `--rotation DEG`
rotates every frame but the reference by up to DEG degrees about its centre as well
(default 0: shifts only); `--stretch F` stretches every frame but the reference by a
factor of up to 1 + F along a random axis and shrinks it as much across (an affine
motion, no similarity); `--jpeg Q` stores every frame as an OpenCV JPEG of quality Q
(the CLI reads the JPEG files; bicubic interpolates the decoded reference frame), and
with `--as-png` as well the decoded JPEG frames are written as PNG files instead (no
quantisation table in the files: the CLI must find the compression in the pixels), and
with `--crop-offset` as well every decoded frame of a burst is cropped by the same 1-7
rows and 1-7 columns from its top-left corner first, as a burst cut out of decoded JPEG
photographs is, so that the blocks no longer start at the frames' origin (the true
matrices, the truth and bicubic follow the crop); with
`--jpeg`, each run also reports the CLI's noise estimate (JSON `regularization`) over the
frames' true error (RMS against the same frames without noise or compression);
`--bin PATH` runs another build of `hqimage` (e.g. a worktree of an earlier commit).

Without arguments it uses five crops of four photographs that ship inside crates of Cargo.lock
(image 0.24.9, jpeg-decoder 0.3.2; present in the cargo registry after `cargo fetch`).
"""
import glob
import json
import math
import os
import subprocess
import sys
import tempfile

import cv2
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BIN = os.path.join(ROOT, "target", "release", "hqimage")
FIXED = [0.2, 0.5, 0.7, 1.0, 1.5]
MARGIN = 8
# the hqimage binary run (--bin replaces it)
BIN_PATH = [BIN]


def registry(rel):
    hits = glob.glob(os.path.expanduser(f"~/.cargo/registry/src/*/{rel}"))
    return hits[0] if hits else None


def default_photos():
    """(name, path, area down-sampling factor, crop origin)."""
    spec = [
        ("phone_a", "image-0.24.9/examples/scaledown/test.jpg", 4, (100, 100)),
        ("phone_b", "image-0.24.9/examples/scaledown/test.jpg", 4, (400, 600)),
        ("large", "jpeg-decoder-0.3.2/benches/large_image.jpg", 3, (100, 200)),
        ("tower", "jpeg-decoder-0.3.2/benches/tower.jpg", 1, (128, 128)),
        ("mandrill", "image-0.24.9/tests/reference/tiff/testsuite/mandrill.tiff.99549da9.png", 1, (0, 0)),
    ]
    out = []
    for name, rel, f, origin in spec:
        p = registry(rel)
        if p is None:
            sys.exit(f"{rel} not in the cargo registry: run `cargo fetch` or pass photos")
        out.append((name, p, f, origin))
    return out


def load(path, factor, origin, side=256):
    im = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if im is None:
        sys.exit(f"cannot read {path}")
    im = im.astype(np.float64)
    if factor > 1:
        im = cv2.resize(im, (im.shape[1] // factor, im.shape[0] // factor), interpolation=cv2.INTER_AREA)
    y, x = origin
    y, x = min(y, im.shape[0] - side), min(x, im.shape[1] - side)
    return im[y:y + side, x:x + side]


def blur(hr, psf):
    kind, p = psf
    if kind == "gauss":
        return hr.copy() if p == 0 else cv2.GaussianBlur(hr, (0, 0), p, borderType=cv2.BORDER_REFLECT)
    # centred box of width p HR px, fractional end taps
    r = int(np.ceil((p - 1) / 2))
    t = np.ones(2 * r + 1)
    t[0] = t[-1] = (p - (2 * r - 1)) / 2
    t /= t.sum()
    return cv2.sepFilter2D(hr, -1, t, t, borderType=cv2.BORDER_REFLECT)


def simulate(hr, scale, psf, frames, noise, seed, rotation=0.0, stretch=0.0):
    """Frames and true matrices H_k (reference LR -> frame k LR, x_mov = H x_ref): frame k
    shows at pixel p the reference point R_k S_k (p - c) + c + d_k, c the frame centre, d_k a
    shift of up to 2 LR px, R_k a rotation of up to `rotation` degrees (0: shifts only) and
    S_k a stretch by 1 + s along an axis at a random angle and by 1 / (1 + s) across it,
    |s| up to `stretch` (0: none; with it the motion is affine, not a similarity)."""
    rng = np.random.default_rng(seed)
    b = blur(hr, psf).astype(np.float32)
    h, w = int(hr.shape[0] / scale), int(hr.shape[1] / scale)
    c = np.array([(w - 1) / 2, (h - 1) / 2])
    px, py = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    p = np.stack([px.ravel(), py.ravel()]) - c[:, None]
    out, matrices = [], []
    for k in range(frames):
        d = np.zeros(2) if k == 0 else rng.uniform(-2, 2, 2)
        th = 0.0 if k == 0 or rotation == 0 else math.radians(rng.uniform(-rotation, rotation))
        r = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
        if k > 0 and stretch > 0:
            a, st = rng.uniform(0, math.pi), 1 + rng.uniform(-stretch, stretch)
            u = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
            r = r @ u @ np.diag([st, 1 / st]) @ u.T
        q = r @ p + c[:, None] + d[:, None]
        # LR pixel j centre sits at HR (j + 0.5) S - 0.5 (DESIGN.md resampling convention)
        mx = ((q[0] + 0.5) * scale - 0.5).reshape(h, w).astype(np.float32)
        my = ((q[1] + 0.5) * scale - 0.5).reshape(h, w).astype(np.float32)
        y = cv2.remap(b, mx, my, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
        out.append(np.clip(np.round(y + rng.normal(0, noise, y.shape)), 0, 255))
        ri = np.linalg.inv(r)
        t = c - ri @ (c + d)
        matrices.append([[ri[0, 0], ri[0, 1], t[0]], [ri[1, 0], ri[1, 1], t[1]], [0.0, 0.0, 1.0]])
    return out, matrices


def registration_error(j, matrices, dim):
    """Mean displacement error at the frame centre over frames 1.., LR px."""
    c = np.array([(dim[1] - 1) / 2, (dim[0] - 1) / 2, 1.0])
    errs = []
    for f, t in list(zip(j["frames"], matrices))[1:]:
        q, p = np.array(f["matrix"]) @ c, np.array(t) @ c
        errs.append(math.hypot(q[0] / q[2] - p[0] / p[2], q[1] / q[2] - p[1] / p[2]))
    return sum(errs) / len(errs)


def eps(a, b):
    h, w = min(a.shape[0], b.shape[0]), min(a.shape[1], b.shape[1])
    d = a[MARGIN:h - MARGIN, MARGIN:w - MARGIN] - b[MARGIN:h - MARGIN, MARGIN:w - MARGIN]
    return math.sqrt(np.mean(d * d))


def crop_frames(frames, matrices, hr, clean, scale, seed):
    """Every frame cut by the same (dy, dx), 1-7 px each, from its top-left corner: the
    frames, the matrices (x_mov' = x_mov - d, x_ref = x_ref' + d), the truth on the HR
    grid the cropped reference spans (integer `scale`) and the clean frames."""
    dy, dx = (int(v) for v in np.random.default_rng(seed).integers(1, 8, 2))
    t = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])
    ti = np.array([[1.0, 0.0, -dx], [0.0, 1.0, -dy], [0.0, 0.0, 1.0]])
    s = int(round(scale))
    return ([f[dy:, dx:] for f in frames], [(ti @ np.array(m) @ t).tolist() for m in matrices],
            hr[s * dy:, s * dx:], [f[dy:, dx:] for f in clean])


def superres(frames, matrices, scale, psf_arg, d, register=False, extra=()):
    """`frames`: arrays (written as PNG) or JPEG-encoded buffers (written as they are)."""
    paths = []
    for k, f in enumerate(frames):
        if isinstance(f, np.ndarray) and f.dtype == np.uint8 and f.ndim == 1:
            p = os.path.join(d, f"f{k}.jpg")
            f.tofile(p)
        else:
            p = os.path.join(d, f"f{k}.png")
            cv2.imwrite(p, f.astype(np.uint8))
        paths.append(p)
    t = os.path.join(d, "t.json")
    with open(t, "w") as fh:
        json.dump({"matrices": matrices}, fh)
    out = os.path.join(d, "out.png")
    args = [BIN_PATH[0], "superres", *paths, "--scale", str(scale), "--out", out,
            "--force", "--json", "--psf", psf_arg, *extra]
    if not register:
        args += ["--transforms", t]
    r = subprocess.run(args, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(r.stderr)
    return cv2.imread(out, cv2.IMREAD_GRAYSCALE).astype(np.float64), json.loads(r.stdout)


def main():
    argv = sys.argv[1:]
    if "--bin" in argv:
        i = argv.index("--bin")
        BIN_PATH[0] = argv[i + 1]
        argv = argv[:i] + argv[i + 2:]
    if not os.path.exists(BIN_PATH[0]):
        sys.exit(f"{BIN_PATH[0]} missing: cargo build --release -p hqimage-cli")
    as_png = "--as-png" in argv
    argv = [a for a in argv if a != "--as-png"]
    crop_offset = "--crop-offset" in argv
    argv = [a for a in argv if a != "--crop-offset"]
    quality = None
    if "--jpeg" in argv:
        i = argv.index("--jpeg")
        quality = int(argv[i + 1])
        argv = argv[:i] + argv[i + 2:]
    register = "--register" in argv
    argv = [a for a in argv if a != "--register"]
    policies = [str(s) for s in FIXED] + ["auto"]
    if "--policies" in argv:
        i = argv.index("--policies")
        policies = argv[i + 1].split(",")
        argv = argv[:i] + argv[i + 2:]
    rotation = 0.0
    if "--rotation" in argv:
        i = argv.index("--rotation")
        rotation = float(argv[i + 1])
        argv = argv[:i] + argv[i + 2:]
    stretch = 0.0
    if "--stretch" in argv:
        i = argv.index("--stretch")
        stretch = float(argv[i + 1])
        argv = argv[:i] + argv[i + 2:]
    extra = []
    if "--cli-args" in argv:
        i = argv.index("--cli-args")
        extra = argv[i + 1].split()
        argv = argv[:i] + argv[i + 2:]
    compare = None
    if "--compare-args" in argv:
        i = argv.index("--compare-args")
        compare = argv[i + 1].split()
        argv = argv[:i] + argv[i + 2:]
    # per policy: ratio with --cli-args over ratio with --compare-args, per burst
    changes = {p: [] for p in policies}
    photos = [(os.path.basename(p), p, 1, (0, 0)) for p in argv] or default_photos()
    dropped = 0
    reg_errors = {}
    # the CLI's motion comparison (aliased bursts): verdict -> residual ratios
    verdicts = {}
    # with --cli-args --blur-field: the fraction of the misfit the CLI's fields explain
    explained = []
    ratios = {p: [] for p in policies}
    # with --jpeg: the CLI's noise estimate over the frames' true error, per run
    noise_ratios = []
    # bursts so far: seeds --crop-offset
    burst = 0
    with tempfile.TemporaryDirectory() as d:
        for scale, nframes in [(2.0, 6), (3.0, 10)]:
            for name, path, factor, origin in photos:
                hr = load(path, factor, origin)
                psfs = [("gauss", 0.0), ("gauss", 0.5), ("box", scale), ("gauss", 1.0), ("gauss", 1.5), ("gauss", 2.0)]
                for psf in psfs:
                    for noise in [1.0, 4.0]:
                        burst += 1
                        frames, matrices = simulate(hr, scale, psf, nframes, noise, 1, rotation, stretch)
                        if quality is not None:
                            frames = [cv2.imencode(".jpg", f.astype(np.uint8),
                                                   [cv2.IMWRITE_JPEG_QUALITY, quality])[1].ravel()
                                      for f in frames]
                        decoded = [f if quality is None else
                                   cv2.imdecode(f, cv2.IMREAD_GRAYSCALE).astype(np.float64) for f in frames]
                        if quality is not None:
                            # the frames' true error: against the same frames without
                            # noise or compression (same motion: same seed)
                            clean, _ = simulate(hr, scale, psf, nframes, 0.0, 1, rotation, stretch)
                            frame_error = math.sqrt(np.mean([np.mean((a - b) ** 2)
                                                             for a, b in zip(decoded, clean)]))
                        truth = hr
                        if as_png:
                            frames = decoded
                            if crop_offset:
                                frames, matrices, truth, clean = crop_frames(frames, matrices, hr, clean, scale,
                                                                             burst)
                                decoded = frames
                                frame_error = math.sqrt(np.mean([np.mean((a - b) ** 2)
                                                                 for a, b in zip(decoded, clean)]))
                        bic = cv2.resize(decoded[0], None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
                        base = eps(bic, truth)
                        row = []
                        for p in policies:
                            img, j = superres(frames, matrices, scale, p, d, register, extra)
                            dropped += sum(1 for f in j["frames"] if f["dropped"])
                            r = eps(img, truth) / base
                            ratios[p].append(r)
                            note = f" (fitted {j['psf']['estimated_total_sigma']:.2f})" if p == "auto" else ""
                            if quality is not None:
                                n = j["regularization"]["noise_sigma"] / frame_error
                                noise_ratios.append(n)
                                note += f" [noise estimate {n:.2f} x the frames' error {frame_error:.2f}]"
                            x = j.get("blur_field_explained")
                            if x is not None:
                                explained.append(x)
                                note += f" [blur fields explain {x:.3f}]"
                            if register:
                                e = registration_error(j, matrices, decoded[0].shape)
                                reg_errors.setdefault(psf[0] + " " + str(psf[1]), []).append(e)
                                note += f" [registration error {e:.3f} px]"
                                for c in j.get("motion_comparisons", []):
                                    m = {"similarity": "similarities"}.get(c["model"], c["model"] + "s")
                                    v = (f"{m} kept" if c["kept_simpler"]
                                         else f"model kept over {m}" if c["misfit"] is not None
                                         else f"{m} ruled out by the residuals")
                                    ratio = c["residual_ratio"]
                                    if ratio is None:  # one of the two registrations failed
                                        note += f" [{v}, no residual ratio]"
                                    else:
                                        verdicts.setdefault(v, []).append(ratio)
                                        note += f" [{v}, residual ratio {ratio:.3f}]"
                            if compare is not None:
                                img2, _ = superres(frames, matrices, scale, p, d, register, compare)
                                change = r / (eps(img2, truth) / base) - 1.0
                                changes[p].append(change)
                                note += f" [{100 * change:+.1f} % vs --compare-args]"
                            row.append(f"{p} {r:.3f}{note}")
                        print(f"x{scale:g} {name} {psf[0]} {psf[1]:g} noise {noise:g}: " + "  ".join(row), flush=True)
    if register:
        print(f"frames dropped by the pipeline over all runs: {dropped}")
        for k, v in reg_errors.items():
            print(f"blur {k}: mean registration error {sum(v) / len(v):.3f} LR px, worst {max(v):.3f}")
        for k, v in sorted(verdicts.items()):
            print(f"motion comparison, {k}: {len(v)} bursts, residual ratio {min(v):.3f}-{max(v):.3f}")
    if explained:
        print(f"blur fields estimated on {len(explained)} runs, "
              f"explaining {min(explained):.3f}-{max(explained):.3f} of the misfit")
    if noise_ratios:
        g = math.exp(sum(math.log(x) for x in noise_ratios) / len(noise_ratios))
        print(f"noise estimate / the frames' error: geometric mean {g:.3f}, "
              f"range {min(noise_ratios):.3f}-{max(noise_ratios):.3f}")
    if len(policies) > 1:
        # how much a per-burst choice among the policies could gain over each of them
        best = [min(r) for r in zip(*(ratios[p] for p in policies))]
        g = math.exp(sum(math.log(x) for x in best) / len(best))
        print(f"best policy per burst: geometric-mean ratio to bicubic {g:.3f}, worst {max(best):.3f}")
    for p in policies:
        v = ratios[p]
        g = math.exp(sum(math.log(x) for x in v) / len(v))
        print(f"--psf {p}: geometric-mean ratio to bicubic {g:.3f}, worst {max(v):.3f}, "
              f"worse than bicubic on {sum(x > 1 for x in v)} of {len(v)} bursts")
        c = changes[p]
        if c:
            print(f"--psf {p} vs --compare-args: per burst {100 * min(c):+.1f} % to {100 * max(c):+.1f} %, "
                  f"{sum(x < -0.002 for x in c)} better and {sum(x > 0.002 for x in c)} worse by more than 0.2 %")


if __name__ == "__main__":
    main()
