//! `cargo xtask peers`: registration accuracy of `hqimage register` beside peer tools
//! (OpenCV's ECC, SIFT + RANSAC, scikit-image's phase correlation) on the pairs of
//! `cargo xtask datasets --only registration`, written to `docs/results/peers.md`.
//!
//! The peers are not dependencies of the project: the task runs
//! `xtask/peers/registration_peers.py` with the Python named by
//! [`crate::bench::PEER_PYTHON_VAR`] (a scratch environment with
//! `opencv-python-headless`, `scikit-image` and `numpy`), which calls our tool through
//! the CLI contract, one process per pair, as an outside script does.

use std::path::Path;
use std::process::Command;

use crate::bench::{PEER_PYTHON_VAR, run_peer_script};

/// The peer script, relative to the workspace root.
const SCRIPT: &str = "xtask/peers/registration_peers.py";

/// Builds the CLI, runs the peer script on the registration manifest and writes
/// `docs/results/peers.md`.
pub fn run(root: &Path) -> Result<(), String> {
    let python = std::env::var_os(PEER_PYTHON_VAR).ok_or_else(|| {
        format!(
            "set {PEER_PYTHON_VAR} to a Python with opencv-python-headless, scikit-image, scipy and numpy \
             (see {SCRIPT})"
        )
    })?;
    let manifest = root.join("datasets/generated/registration/manifest.json");
    if !manifest.is_file() {
        return Err(format!(
            "{} not found: run `cargo xtask datasets --only registration` first",
            manifest.display()
        ));
    }
    eprintln!("xtask peers: cargo build --release -p hqimage-cli");
    let st = Command::new(env!("CARGO"))
        .args(["build", "--release", "-p", "hqimage-cli", "--bin", "hqimage"])
        .current_dir(root)
        .status()
        .map_err(|e| format!("cargo build: {e}"))?;
    if !st.success() {
        return Err("cargo build -p hqimage-cli failed".into());
    }
    let binary = root.join("target/release/hqimage");
    let rows = run_peer_script(root, &python, SCRIPT, &[manifest.as_os_str(), binary.as_os_str()])?;
    let md = format!(
        "# Registration: hqimage and peer tools on the same pairs\n\n\
         Made by `{PEER_PYTHON_VAR}=<python with opencv-python-headless, scikit-image, scipy> cargo xtask peers` \
         (script `{SCRIPT}`) on the pairs of `cargo xtask datasets --only registration` (the sets of \
         `registration.md`, 256 x 256, x_mov = H x_ref). Each cell: eps_ms (eq 3.19, pixels) against the \
         true matrix, `median / mean` over the pairs that gave an estimate; in brackets the failures (an \
         error or no estimate) and the silent wrong answers (eps_ms > 1 px). `hqimage phase` is \
         `hqimage register REF MOV --model M --method phase --json`, one process per pair, and `hqimage \
         ransac` the same with `--method ransac` (corner features on a pyramid, oriented descriptors, \
         RANSAC, inliers refined by patch alignment: the peer of SIFT + RANSAC). OpenCV's ECC \
         starts from the identity, as ours does; it has no similarity motion, so similarity pairs get its \
         affine one. scikit-image's `phase_cross_correlation` estimates a translation only and cannot \
         represent the rotation and scale of these pairs. On the `periodic` set (checkerboards and \
         sinusoid mixtures) the requirement is no silent wrong answer: shifts up to 6 px against repeat \
         lags of 3-8 px, so an answer is a guess at which copy is meant. The sets marked `(OpenCV warp)` \
         and `(scipy spline warp)` are the `noise` and `projective` pairs with the moving image made \
         again from the reference by independent code, and the `large motion` sets are the capture \
         range: the `noise` set's references under shifts, rotations up to 180° and scales 0.75-1.33, \
         asked as similarities; the `photos` sets are 256 x 256 crops of the test photographs that ship \
         in crates of Cargo.lock (present after `cargo fetch`), the moving image the same window of the \
         photograph under a random transform, independent noise on both (the script's docstring has the \
         details).\n\n{}",
        rows
    );
    print!("{md}");
    crate::write_result(root, "peers.md", &md)
}
