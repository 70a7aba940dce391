//! Maintainer tasks of the hqimage workspace (`cargo xtask ...`, DESIGN.md's benchmark
//! and table contract):
//!
//! * `datasets [--only SET]` — regenerate the synthetic benchmark sets into
//!   `datasets/generated/`
//! * `tables [--check] [--only TABLE]` — run the experiments on them, print the error
//!   tables beside the thesis figures, write them to `docs/results/`; `--check` compares
//!   against `datasets/bounds.toml` and fails on any miss; `--only` runs one table
//! * `reproduce` — datasets + tables + plots: the main job
//! * `bench` — run the criterion benches and summarise them
//! * `theory` — the local-phase error theory of thesis Fig 3.4
//! * `peers` — registration accuracy beside OpenCV and scikit-image on the same pairs
//!   (needs a Python with those tools: [`bench::PEER_PYTHON_VAR`])
//!
//! The tables cover registration (ch 3.7), super-resolution (ch 3.7.3),
//! projector-camera artifact removal (ch 5.5), zoom-lens calibration (4.4) and
//! optimal-zoom prediction (4.5).

mod bench;
mod bounds;
mod datasets;
mod lens;
mod oracle;
mod peers;
mod procam;
mod registration;
mod sampler;
mod superres;
mod theory;
mod zoom;

use std::path::{Path, PathBuf};

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(name = "xtask", about = "hqimage maintainer tasks")]
struct Cli {
    #[command(subcommand)]
    command: Task,
}

#[derive(Debug, Subcommand)]
enum Task {
    /// Regenerate the synthetic benchmark data sets into datasets/generated/.
    Datasets {
        /// Registration spec to use instead of datasets/registration.toml.
        #[arg(long, value_name = "TOML")]
        spec: Option<PathBuf>,
        /// Only this set: registration, superres, procam, lens or zoom.
        #[arg(long, value_parser = ["registration", "superres", "procam", "lens", "zoom"])]
        only: Option<String>,
    },
    /// Run the experiments and print/write the error tables.
    Tables {
        /// Compare against datasets/bounds.toml and exit non-zero on any miss.
        #[arg(long)]
        check: bool,
        /// Only this table (and its bounds): registration, superres, procam, lens or zoom.
        #[arg(long, value_parser = ["registration", "superres", "procam", "lens", "zoom"])]
        only: Option<String>,
    },
    /// Datasets, tables and plots: the main job.
    Reproduce,
    /// The local-phase error theory of thesis Fig 3.4 (table and plot in docs/results/).
    Theory,
    /// Run the criterion benches and summarise them in docs/results/bench.md.
    Bench {
        /// Only this crate.
        #[arg(long)]
        only: Option<String>,
    },
    /// Registration accuracy of hqimage beside OpenCV and scikit-image on the registration
    /// pairs (docs/results/peers.md); needs HQ_PEER_PYTHON.
    Peers,
}

/// The workspace root (the parent of this crate).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// Writes `docs/results/NAME`.
pub fn write_result(root: &Path, name: &str, text: &str) -> Result<(), String> {
    let dir = root.join("docs/results");
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    std::fs::write(dir.join(name), text).map_err(|e| format!("{name}: {e}"))
}

fn datasets(root: &Path, spec: Option<&Path>, only: Option<&str>) -> Result<(), String> {
    let run = |t: &str| only.is_none_or(|o| o == t);
    let generated = root.join("datasets/generated");
    if run("superres") {
        superres::generate(&generated)?;
        println!(
            "super-resolution sets in {}",
            generated.join("superres").display()
        );
    }
    if run("procam") {
        procam::generate(&generated)?;
        println!(
            "projector-camera captures in {}",
            generated.join("procam").display()
        );
    }
    if run("lens") {
        lens::generate(&generated)?;
        println!("zoom-lens focus sweeps in {}", generated.join("lens").display());
    }
    if run("zoom") {
        zoom::generate(&generated)?;
        println!("optimal-zoom test images in {}", generated.join("zoom").display());
    }
    if !run("registration") {
        return Ok(());
    }
    let default_spec = root.join("datasets/registration.toml");
    let spec = datasets::read_spec(spec.unwrap_or(&default_spec))?;
    let out = generated.join("registration");
    let t0 = std::time::Instant::now();
    let m = datasets::generate_registration(&spec, &out)?;
    let mut counts = std::collections::BTreeMap::<&str, usize>::new();
    for p in &m.pairs {
        *counts.entry(p.set.as_str()).or_default() += 1;
    }
    println!(
        "registration: {} pairs of {}x{} in {} ({:.1} s)",
        m.pairs.len(),
        spec.cols,
        spec.rows,
        out.display(),
        t0.elapsed().as_secs_f64()
    );
    for (set, n) in counts {
        println!("  {set:<12} {n:>4} pairs");
    }
    Ok(())
}

fn tables(root: &Path, check: bool, only: Option<&str>) -> Result<bool, String> {
    let generated = root.join("datasets/generated");
    let run = |t: &str| only.is_none_or(|o| o == t);
    let mut figures = Vec::new();
    if run("registration") {
        let (md, figs) = registration::run(&generated.join("registration"))?;
        print!("{md}");
        write_result(root, "registration.md", &md)?;
        figures.extend(figs);
    }
    if run("superres") {
        let (md, figs) = superres::tables(&generated, &root.join("docs/results/superres.md"))?;
        print!("{md}");
        figures.extend(figs);
    }
    if run("procam") {
        let (md, figs) = procam::tables(&generated)?;
        print!("{md}");
        write_result(root, "procam.md", &md)?;
        figures.extend(figs);
    }
    if run("lens") {
        let (md, figs) = lens::tables(&generated)?;
        print!("{md}");
        write_result(root, "lens.md", &md)?;
        figures.extend(figs);
    }
    if run("zoom") {
        let (md, figs) = zoom::tables(&generated)?;
        print!("{md}");
        write_result(root, "zoom.md", &md)?;
        figures.extend(figs);
    }
    if !check {
        return Ok(true);
    }
    let misses = bounds::check(&figures, &root.join("datasets/bounds.toml"), only)?;
    for m in &misses {
        eprintln!("bound missed: {m}");
    }
    println!("bounds: {} missed", misses.len());
    Ok(misses.is_empty())
}

fn theory(root: &Path) -> Result<(), String> {
    theory::run(&root.join("docs/results"))
}

fn main() {
    let cli = Cli::parse();
    let root = workspace_root();
    let result = match cli.command {
        Task::Datasets { spec, only } => datasets(&root, spec.as_deref(), only.as_deref()),
        Task::Tables { check, only } => tables(&root, check, only.as_deref()).and_then(|ok| {
            if ok {
                Ok(())
            } else {
                Err("bounds check failed".into())
            }
        }),
        Task::Reproduce => datasets(&root, None, None)
            .and_then(|()| tables(&root, false, None))
            .and_then(|_| theory(&root)),
        Task::Theory => theory(&root),
        Task::Bench { only } => bench::run(&root, only.as_deref()),
        Task::Peers => peers::run(&root),
    };
    if let Err(e) = result {
        eprintln!("xtask: {e}");
        std::process::exit(1);
    }
}
