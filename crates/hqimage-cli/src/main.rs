//! `hqimage`: the command-line program of the hqimage workspace.
//!
//! Subcommands follow the command-line contract of DESIGN.md. With `--json` a command
//! prints one JSON object on stdout and nothing else there; messages and progress go to
//! stderr. Exit status: 0 success, 1 processing failure, 2 bad usage or unreadable input.

mod allocator;
mod degrade;
mod error;
mod lens_cmd;
mod output;
mod procam_cmd;
mod progress;
mod register_cmd;
mod superres_cmd;
mod threads;
mod zoom_cmd;

use clap::{Parser, Subcommand};

use crate::error::CliError;

/// High-quality image reconstruction: sub-pixel registration, super-resolution and more.
#[derive(Debug, Parser)]
#[command(name = "hqimage", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Apply the forward imaging model (warp, blur, decimation, illumination, noise, JPEG) to an image.
    Degrade(degrade::DegradeArgs),
    /// Register two images: print H with x_mov = H x_ref.
    Register(register_cmd::RegisterArgs),
    /// Multi-frame super-resolution of a burst of frames.
    Superres(superres_cmd::SuperresArgs),
    /// Remove projector pixelation and defocus from a capture of a projected image.
    Procam(procam_cmd::ProcamArgs),
    /// Calibrate zoom lenses from checkerboard captures; plan the right zoom.
    Lens(lens_cmd::LensArgs),
    /// Predict the resolution front of an image and the zoom it needs.
    Zoom(zoom_cmd::ZoomArgs),
    /// Train a zoom model from images that single-image SR can enlarge further.
    #[command(name = "zoom-train")]
    ZoomTrain(zoom_cmd::ZoomTrainArgs),
}

fn main() {
    allocator::keep_freed_memory();
    threads::work_on_main_thread();
    let cli = Cli::parse();
    let result: Result<(), CliError> = match &cli.command {
        Command::Degrade(a) => degrade::run(a),
        Command::Register(a) => register_cmd::run(a),
        Command::Superres(a) => superres_cmd::run(a),
        Command::Procam(a) => procam_cmd::run(a),
        Command::Lens(a) => lens_cmd::run(a),
        Command::Zoom(a) => zoom_cmd::run(a),
        Command::ZoomTrain(a) => zoom_cmd::run_train(a),
    };
    if let Err(e) = result {
        eprintln!("hqimage: {e}");
        std::process::exit(e.exit_code());
    }
}
