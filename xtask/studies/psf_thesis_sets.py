#!/usr/bin/env python3
"""What the CLI's PSF choice costs on the ch 3.7.3 data sets, whose blur is known.

For each set at noise sigma 1 and 6, `hqimage superres` runs through the CLI contract
with the true transforms and each `--psf` policy (default `1`, `auto` — the CLI's
default — and `own`, the set's own PSF from the manifest; set 2: its mid-range
sigma; `--policies P,...` to choose, e.g. `auto:0.5,auto:0.7`), and prints
eps_re / eps_re(bicubic)
against the truth (set 3: the truth lit by the reference frame's gain, as in
`cargo xtask tables`), an 8-pixel border left out.

    cargo xtask datasets && cargo build --release -p hqimage-cli
    $HQ_PEER_PYTHON xtask/studies/psf_thesis_sets.py [--policies P,...]
"""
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
DATA = os.path.join(ROOT, "datasets", "generated", "superres")
MARGIN = 8


def grey(path):
    im = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if im is None:
        sys.exit(f"cannot read {path}: run `cargo xtask datasets`")
    return im.astype(np.float64)


def eps(a, b):
    h, w = min(a.shape[0], b.shape[0]), min(a.shape[1], b.shape[1])
    d = a[MARGIN:h - MARGIN, MARGIN:w - MARGIN] - b[MARGIN:h - MARGIN, MARGIN:w - MARGIN]
    return math.sqrt(np.mean(d * d))


def main():
    if not os.path.exists(BIN):
        sys.exit(f"{BIN} missing: cargo build --release -p hqimage-cli")
    policies = ["1", "auto", "own"]
    if "--policies" in sys.argv:
        policies = sys.argv[sys.argv.index("--policies") + 1].split(",")
    logs = {p: [] for p in policies}
    with open(os.path.join(DATA, "manifest.json")) as fh:
        levels = json.load(fh)["levels"]
    with tempfile.TemporaryDirectory() as d:
        for lv in levels:
            if lv["sigma"] not in (1.0, 6.0):
                continue
            truth = grey(os.path.join(DATA, lv["hr"]))
            if lv.get("reference_gain"):
                gain = cv2.imread(os.path.join(DATA, lv["reference_gain"]), cv2.IMREAD_UNCHANGED)
                gain = gain.astype(np.float64) / (65535.0 if gain.dtype == np.uint16 else 255.0)
                if gain.shape != truth.shape:
                    gain = cv2.resize(gain, (truth.shape[1], truth.shape[0]), interpolation=cv2.INTER_LINEAR)
                truth = truth * gain
            frames = [os.path.join(DATA, f) for f in lv["frames"]]
            t = os.path.join(d, "t.json")
            with open(t, "w") as fh:
                json.dump({"matrices": lv["transforms"]}, fh)
            s = lv["scale"]
            bic = cv2.resize(grey(frames[0]), None, fx=s, fy=s, interpolation=cv2.INTER_CUBIC)
            base = eps(bic, truth)
            own = lv["psf"]["sigma"] if lv["psf"]["kind"] == "gaussian" else None
            if lv.get("varying_blur"):
                lo, hi = lv["varying_blur"]
                own = 0.5 * (lo + hi)
            row = []
            for policy in policies:
                psf = f"{own:.4f}" if policy == "own" else policy
                out = os.path.join(d, "o.png")
                r = subprocess.run([BIN, "superres", *frames, "--scale", str(s), "--out", out, "--force",
                                    "--json", "--transforms", t, "--psf", psf], capture_output=True, text=True)
                if r.returncode != 0:
                    sys.exit(r.stderr)
                j = json.loads(r.stdout)
                note = f" (fitted {j['psf']['estimated_total_sigma']:.2f})" if psf == "auto" else ""
                ratio = eps(grey(out), truth) / base
                logs[policy].append(math.log(ratio))
                row.append(f"--psf {psf}: {ratio:.3f}{note}")
            print(f"set {lv['set']} sigma {lv['sigma']:g}: " + "  ".join(row), flush=True)
    for p, v in logs.items():
        print(f"--psf {p}: geometric-mean ratio to bicubic {math.exp(sum(v) / len(v)):.3f}")


if __name__ == "__main__":
    main()
