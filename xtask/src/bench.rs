//! `cargo xtask bench`: runs the criterion benches of every crate that has them and
//! summarises the medians in `docs/results/bench.md`.

use std::path::Path;
use std::process::Command;

/// Crates with criterion benches, in dependency order.
pub const BENCH_CRATES: &[&str] = &[
    "localphase",
    "register",
    "srrecon",
    "mrf-bp",
    "procam",
    "zoomlens-calib",
    "zoomnet",
];

/// One benchmark's median from criterion's `estimates.json`.
#[derive(Debug, Clone)]
pub struct BenchFigure {
    /// Criterion's id (group/function/parameter).
    pub id: String,
    /// Median in milliseconds.
    pub median_ms: f64,
}

fn collect(dir: &Path, root: &Path, out: &mut Vec<BenchFigure>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            if p.file_name().is_some_and(|n| n == "new") {
                let est = p.join("estimates.json");
                if let Ok(text) = std::fs::read_to_string(&est)
                    && let Ok(v) = serde_json::from_str::<serde_json::Value>(&text)
                    && let Some(ns) = v["median"]["point_estimate"].as_f64()
                {
                    let id = p
                        .parent()
                        .and_then(|q| q.strip_prefix(root).ok())
                        .map(|q| q.to_string_lossy().into_owned())
                        .unwrap_or_default();
                    out.push(BenchFigure {
                        id,
                        median_ms: ns / 1e6,
                    });
                }
            } else {
                collect(&p, root, out);
            }
        }
    }
}

/// Reads every criterion result under `target/criterion`.
pub fn read_results(root: &Path) -> Vec<BenchFigure> {
    let crit = root.join("target/criterion");
    let mut out = Vec::new();
    collect(&crit, &crit, &mut out);
    out.sort_by(|a, b| a.id.cmp(&b.id));
    out
}

/// Runs the benches (all crates that have a `benches/` folder) and writes the summary.
pub fn run(root: &Path, only: Option<&str>) -> Result<(), String> {
    for krate in BENCH_CRATES {
        if only.is_some_and(|o| o != *krate) || !root.join("crates").join(krate).join("benches").is_dir() {
            continue;
        }
        eprintln!("xtask bench: cargo bench -p {krate}");
        let st = Command::new(env!("CARGO"))
            .args(["bench", "-p", krate])
            .current_dir(root)
            .status()
            .map_err(|e| e.to_string())?;
        if !st.success() {
            return Err(format!("cargo bench -p {krate} failed"));
        }
    }
    let figures = read_results(root);
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let mut md = format!(
        "# Benchmarks\n\nMedians from criterion (`cargo xtask bench`), measured on a machine with {cores} cores.\n\n| benchmark | median (ms) |\n|---|---:|\n"
    );
    for f in &figures {
        md.push_str(&format!("| {} | {:.3} |\n", f.id, f.median_ms));
    }
    if let Some(python) = std::env::var_os(PEER_PYTHON_VAR) {
        md.push_str(&peer_section(root, &python)?);
    }
    print!("{md}");
    crate::write_result(root, "bench.md", &md)
}

/// Environment variable naming a Python with OpenCV (a scratch environment: OpenCV is
/// not a dependency of the project); when set, `cargo xtask bench` also times the peer
/// tool on the register bench's pair right after our benches.
pub const PEER_PYTHON_VAR: &str = "HQ_PEER_PYTHON";

/// Runs `xtask/peers/opencv_ecc.py` with `python` and returns its table section.
fn peer_section(root: &Path, python: &std::ffi::OsStr) -> Result<String, String> {
    let rows = run_peer_script(root, python, "xtask/peers/opencv_ecc.py", &[])?;
    Ok(format!(
        "\n## Peer tools on the `register_affine_512` pair, same run\n\n\
         `{PEER_PYTHON_VAR}=<python with opencv-python-headless> cargo xtask bench` \
         (script `xtask/peers/opencv_ecc.py`, median of 9 runs):\n\n\
         | tool | median (ms) | accuracy |\n|---|---:|---|\n{rows}"
    ))
}

/// Runs the peer script `script` (relative to `root`) with `python` and `args`, in
/// `root`, and returns its standard output.
pub fn run_peer_script(
    root: &Path,
    python: &std::ffi::OsStr,
    script: &str,
    args: &[&std::ffi::OsStr],
) -> Result<String, String> {
    let script = root.join(script);
    eprintln!("xtask: {} {}", python.to_string_lossy(), script.display());
    let out = Command::new(python)
        .arg(&script)
        .args(args)
        .current_dir(root)
        .output()
        .map_err(|e| format!("{PEER_PYTHON_VAR}: cannot run {}: {e}", python.to_string_lossy()))?;
    if !out.status.success() {
        return Err(format!(
            "peer script {} failed: {}",
            script.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}
