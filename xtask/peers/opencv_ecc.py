#!/usr/bin/env python3
"""Times OpenCV's ECC registration on the pair of `cargo bench -p register`.

The pair (16-bit PNGs and the true matrix, x_mov = H x_ref) is written by the bench to
target/bench-pairs/. OpenCV is not a dependency of the project: install it in a
scratch environment only to measure,

    python3 -m venv /tmp/cvenv
    /tmp/cvenv/bin/pip install opencv-python-headless numpy
    cargo bench -p register
    /tmp/cvenv/bin/python xtask/peers/opencv_ecc.py

or let `cargo xtask bench` run it: `HQ_PEER_PYTHON=/tmp/cvenv/bin/python cargo xtask
bench` appends these rows to docs/results/bench.md.

Prints one markdown table row per variant: the median of 9 runs (ms) and the mean
shift error eps_ms (eq 3.19, pixels) against the true matrix. OpenCV's ECC warp maps
template (reference) coordinates to input (moving) coordinates, the same direction as
ours, so its matrix is compared directly.
"""

import json
import pathlib
import sys
import time

import cv2
import numpy as np

RUNS = 9
# Same stopping rule for every variant: 200 iterations or an update below 1e-6.
CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 200, 1e-6)


def load(path):
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        sys.exit(f"cannot read {path}: run `cargo bench -p register` first")
    # 16-bit codes 0..65535 are grey levels 0..255 (imaging::io)
    return img.astype(np.float32) / 257.0


def eps_ms(w, truth, shape):
    """Mean shift error (eq 3.19) of a 2x3 or 3x3 matrix against the true 3x3 one."""
    h = w if w.shape == (3, 3) else np.vstack([w, [0.0, 0.0, 1.0]])
    ys, xs = np.mgrid[0 : shape[0], 0 : shape[1]]
    p = np.stack([xs.ravel(), ys.ravel(), np.ones(xs.size)])
    a, b = h @ p, truth @ p
    a, b = a[:2] / a[2], b[:2] / b[2]
    return float(np.mean(np.hypot(a[0] - b[0], a[1] - b[1])))


def time_variant(fn):
    times, w = [], None
    for _ in range(RUNS):
        t0 = time.perf_counter()
        _, w = fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times)), w


def main():
    root = pathlib.Path(__file__).resolve().parents[2]
    d = root / "target" / "bench-pairs"
    ref, mov = load(d / "affine512_ref.png"), load(d / "affine512_mov.png")
    truth = np.array(json.loads((d / "affine512_truth.json").read_text())["matrix"])
    eye = np.eye(2, 3, dtype=np.float32)

    def single():
        return cv2.findTransformECC(ref, mov, eye.copy(), cv2.MOTION_AFFINE, CRITERIA, None, 1)

    def multi():
        p = cv2.ECCParameters()
        p.motionType = cv2.MOTION_AFFINE
        p.criteria = CRITERIA
        return cv2.findTransformECCMultiScale(ref, mov, eye.copy(), p)

    variants = [("findTransformECC", single)]
    if hasattr(cv2, "findTransformECCMultiScale"):
        variants.append(("findTransformECCMultiScale", multi))
    for threads in (1, cv2.getNumberOfCPUs()):
        cv2.setNumThreads(threads)
        for name, fn in variants:
            ms, w = time_variant(fn)
            print(
                f"| OpenCV {cv2.__version__} {name}, {threads} thread(s) | {ms:.3f} "
                f"| eps_ms {eps_ms(w, truth, ref.shape):.4f} px |"
            )


if __name__ == "__main__":
    main()
