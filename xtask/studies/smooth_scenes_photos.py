#!/usr/bin/env python3
"""Where the smooth-scene prior of `srrecon::map` (`SmoothScenes`) fires on photographs.

Bursts of 128 x 128 crops of the photographs of `psf_photos.py` (five crops of each of
its five 256 x 256 images; the same OpenCV simulator: x2, 6 frames, Gaussian blur sigma
0.5 and 1 HR px, noise sigma 1 and 4) go through `hqimage superres` with the true
transforms and PSF; the study prints every burst on which the Gaussian share
(`regularization.gaussian_share` of the JSON) is above zero and the count over all
100, with eps_re / eps_re(bicubic).

    HQ_PEER_PYTHON=/path/to/python-with-numpy-and-opencv
    cargo build --release -p hqimage-cli
    $HQ_PEER_PYTHON xtask/studies/smooth_scenes_photos.py
"""
import json
import math
import os
import subprocess
import sys
import tempfile

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import psf_photos as P  # noqa: E402

CROPS = [(0, 0), (0, 128), (128, 0), (128, 128), (64, 64)]


def main():
    if not os.path.exists(P.BIN):
        sys.exit(f"{P.BIN} missing: cargo build --release -p hqimage-cli")
    fired, ratios = [], []
    with tempfile.TemporaryDirectory() as d:
        for name, path, factor, origin in P.default_photos():
            full = P.load(path, factor, origin)
            for oy, ox in CROPS:
                hr = full[oy:oy + 128, ox:ox + 128]
                for sigma in [0.5, 1.0]:
                    for noise in [1.0, 4.0]:
                        frames, shifts = P.simulate(hr, 2.0, ("gauss", sigma), 6, noise, 1)
                        bic = cv2.resize(frames[0], None, fx=2, fy=2, interpolation=cv2.INTER_CUBIC)
                        img, j = P.superres(frames, shifts, 2.0, str(sigma), d)
                        r = P.eps(img, hr) / P.eps(bic, hr)
                        ratios.append(r)
                        share = j["regularization"]["gaussian_share"]
                        if share > 0:
                            fired.append(r)
                            print(f"{name} crop ({oy}, {ox}) blur {sigma} noise {noise}: "
                                  f"share {share:.3f}, ratio to bicubic {r:.3f}", flush=True)
    g = math.exp(sum(math.log(x) for x in ratios) / len(ratios))
    print(f"{len(ratios)} bursts: Gaussian share above zero on {len(fired)}; "
          f"geometric-mean ratio to bicubic {g:.3f}")


if __name__ == "__main__":
    main()
