//! Projector-camera experiments of thesis ch 5.5 on simulated captures with a known
//! projector lattice: localisation of the projected pixels (centre error, detection,
//! lattice index) and restoration against the artifact-free capture of eq 5.2.
//!
//! `generate` writes `datasets/generated/procam/<case>/{captured,ideal}.png`, the true
//! centres `centers.csv` (`x,y,i,j`, the CLI's format) and `manifest.json`; `tables`
//! runs `procam` on them and writes `docs/results/procam.md`.

use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use imaging::Image;
use imaging::geometry::Transform;
use imaging::io::{BitDepth, load_grey, save_grey};
use imaging::metrics::rmse;
use imaging::scenes::{Scene, render};
use procam::accuracy::centre_accuracy;
use procam::lattice::{LatticeConfig, index_lattice};
use procam::locate::{CentreMethod, FrequencySearch};
use procam::reformation::{ReformationConfig, simulate};
use procam::restore::{CellValues, RestoreConfig, restore};
use procam::{Centre, ProcamConfig, restore_capture};
use serde::{Deserialize, Serialize};

use crate::bounds::Figure;

/// Camera image size of every case.
const CAMERA: (usize, usize) = (360, 480);
/// Display (projector) image size: covers the camera at about 5 px per projector pixel.
const DISPLAY: (usize, usize) = (80, 104);
/// Camera pixels per projector pixel of the planar cases.
const PITCH: f64 = 5.0;
/// True centres this far inside the camera image are scored, pixels.
const BORDER: f64 = 8.0;
/// A located centre farther than this from every true one is unmatched, pixels.
const MATCH_RADIUS: f64 = 2.0;

fn err<E: std::fmt::Display>(what: &'static str) -> impl Fn(E) -> String {
    move |e| format!("procam {what}: {e}")
}

/// One simulated set-up.
struct Case {
    name: &'static str,
    what: &'static str,
    scene: Scene,
    textured: bool,
    cfg: ReformationConfig,
}

fn rotated(angle: f64, pitch: f64) -> Transform {
    let (c, s) = (angle.cos(), angle.sin());
    Transform::affine(pitch * c, -pitch * s, pitch * s, pitch * c, 6.3, 4.6)
}

fn cases() -> Vec<Case> {
    let base = ReformationConfig {
        camera_dim: CAMERA,
        projector_to_camera: rotated(0.08, PITCH),
        ..Default::default()
    };
    let tilt = Transform::from_matrix([[4.6, 0.4, 8.0], [-0.25, 4.4, 6.0], [3.5e-4, 2.5e-4, 1.0]])
        .unwrap_or_default();
    let with = |f: &dyn Fn(&mut ReformationConfig)| {
        let mut c = base.clone();
        f(&mut c);
        c
    };
    vec![
        Case {
            name: "focus",
            what: "planar textureless, in focus (projector blur 0.5 px)",
            scene: Scene::Mixed,
            textured: false,
            cfg: base.clone(),
        },
        Case {
            name: "defocus1",
            what: "slight defocus (blur 1.0 px)",
            scene: Scene::Mixed,
            textured: false,
            cfg: with(&|c| c.projector_blur = 1.0),
        },
        Case {
            name: "defocus2",
            what: "strong defocus (blur 1.5 px, gaps barely visible)",
            scene: Scene::Mixed,
            textured: false,
            cfg: with(&|c| c.projector_blur = 1.5),
        },
        Case {
            name: "text",
            what: "text slide, fill factor 0.8, noise 2",
            scene: Scene::Text,
            textured: false,
            cfg: with(&|c| {
                c.fill_factor = 0.8;
                c.noise_sigma = 2.0;
            }),
        },
        Case {
            name: "textured",
            what: "planar textured scene (foliage albedo 0.3-1)",
            scene: Scene::Mixed,
            textured: true,
            cfg: base.clone(),
        },
        Case {
            name: "tilted",
            what: "tilted plane (homography, 4-6 px per projector pixel)",
            scene: Scene::Mixed,
            textured: false,
            cfg: with(&|c| c.projector_to_camera = tilt),
        },
        Case {
            name: "curved",
            what: "curved screen (radial, pitch +20 % to the corners; ch 5.5.3's 3D objects)",
            scene: Scene::Mixed,
            textured: false,
            cfg: with(&|c| c.distortion = 0.2),
        },
        Case {
            name: "coarse",
            what: "closer camera: 8 px per projector pixel, rotated 0.3 rad",
            scene: Scene::Mixed,
            textured: false,
            cfg: with(&|c| c.projector_to_camera = rotated(0.3, 8.0)),
        },
        Case {
            name: "dim",
            what: "dim projection (gain 0.4), noise 4, camera blur 0.5 px",
            scene: Scene::Buildings,
            textured: false,
            cfg: with(&|c| {
                c.gain = 0.4;
                c.noise_sigma = 4.0;
                c.camera_blur = 0.5;
            }),
        },
    ]
}

#[derive(Debug, Serialize, Deserialize)]
struct CaseRecord {
    name: String,
    what: String,
    fill_factor: f64,
    projector_blur: f64,
    camera_blur: f64,
    noise_sigma: f64,
    textured: bool,
    /// Camera pixels per projector pixel (at the image centre).
    pitch: f64,
}

#[derive(Debug, Serialize, Deserialize)]
struct Manifest {
    camera: (usize, usize),
    cases: Vec<CaseRecord>,
}

fn write_centres(path: &Path, centres: &[Centre]) -> Result<(), String> {
    let mut s = String::from("x,y,i,j\n");
    for c in centres {
        let _ = writeln!(s, "{:.6},{:.6},{},{}", c.x, c.y, c.i, c.j);
    }
    std::fs::write(path, s).map_err(err("write centres"))
}

fn read_centres(path: &Path) -> Result<Vec<Centre>, String> {
    let text = std::fs::read_to_string(path).map_err(err("read centres"))?;
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let num = |k: usize| {
                f.get(k)
                    .ok_or_else(|| format!("procam centres: short line {l:?}"))
            };
            Ok(Centre {
                x: num(0)?.parse().map_err(err("parse x"))?,
                y: num(1)?.parse().map_err(err("parse y"))?,
                i: num(2)?.parse().map_err(err("parse i"))?,
                j: num(3)?.parse().map_err(err("parse j"))?,
            })
        })
        .collect()
}

/// Writes the procam cases under `out_dir/procam/`.
pub fn generate(out_dir: &Path) -> Result<(), String> {
    let root = out_dir.join("procam");
    let mut records = Vec::new();
    for (k, case) in cases().iter().enumerate() {
        let display = render(case.scene, DISPLAY, 100 + k as u64).map_err(err("render display"))?;
        let albedo = if case.textured {
            let a = render(Scene::Foliage, CAMERA, 7).map_err(err("render albedo"))?;
            Some(a.mapv(|v| 0.3 + 0.7 * v / 255.0))
        } else {
            None
        };
        let cfg = ReformationConfig {
            seed: 50 + k as u64,
            ..case.cfg.clone()
        };
        let cap =
            simulate(display.view(), albedo.as_ref().map(|a| a.view()), &cfg).map_err(err("simulate"))?;
        let dir = root.join(case.name);
        std::fs::create_dir_all(&dir).map_err(err("mkdir"))?;
        save_grey(dir.join("captured.png"), cap.captured.view(), BitDepth::Eight)
            .map_err(err("save captured"))?;
        save_grey(dir.join("ideal.png"), cap.ideal.view(), BitDepth::Sixteen).map_err(err("save ideal"))?;
        write_centres(&dir.join("centers.csv"), &cap.centres)?;
        records.push(CaseRecord {
            name: case.name.into(),
            what: case.what.into(),
            fill_factor: cfg.fill_factor,
            projector_blur: cfg.projector_blur,
            camera_blur: cfg.camera_blur,
            noise_sigma: cfg.noise_sigma,
            textured: case.textured,
            pitch: pitch_at_centre(&cfg),
        });
    }
    let json = serde_json::to_string_pretty(&Manifest {
        camera: CAMERA,
        cases: records,
    })
    .map_err(err("manifest"))?;
    std::fs::write(root.join("manifest.json"), json).map_err(err("write manifest"))
}

/// Camera pixels per projector pixel at the camera image's centre (the mean of the
/// two lattice steps there).
fn pitch_at_centre(cfg: &ReformationConfig) -> f64 {
    let t = &cfg.projector_to_camera;
    let centre = (0.5 * cfg.camera_dim.1 as f64, 0.5 * cfg.camera_dim.0 as f64);
    let Some((u, v)) = t.inverse().ok().and_then(|inv| inv.try_apply(centre.0, centre.1)) else {
        return f64::NAN;
    };
    let at = |a: f64, b: f64| t.try_apply(a, b).unwrap_or((f64::NAN, f64::NAN));
    let (p, pi, pj) = (at(u, v), at(u + 1.0, v), at(u, v + 1.0));
    0.5 * ((pi.0 - p.0).hypot(pi.1 - p.1) + (pj.0 - p.0).hypot(pj.1 - p.1))
}

/// The thesis's method: its fixed frequency search (0.16–0.24 cycles/pixel), centroid
/// centres, no lattice smoothing or completion, 3 x 3 window values,
/// high-pixels keeping half their value on textured scenes.
fn thesis_config(textured: bool) -> ProcamConfig {
    let mut c = ProcamConfig::default();
    c.locate.frequency = FrequencySearch::Fixed;
    c.locate.centre = CentreMethod::Centroid;
    c.lattice.smoothing_radius = 0;
    c.lattice.fill_passes = 0;
    c.restore.values = CellValues::CentreWindow { radius: 1 };
    c.restore.texture = if textured { 0.5 } else { 0.0 };
    c
}

/// Gaussian low-pass of the capture at 0.4 lattice periods: the usual way to hide a
/// screen-door pattern.
fn low_pass(img: &Image, period: f64) -> Result<Image, String> {
    imaging::blur::gaussian_blur(img.view(), LOW_PASS_PERIODS * period).map_err(err("low-pass"))
}
const LOW_PASS_PERIODS: f64 = 0.4;

/// Runs the experiments; returns the Markdown page and the figures.
pub fn tables(gen_dir: &Path) -> Result<(String, Vec<Figure>), String> {
    let root = gen_dir.join("procam");
    let text = std::fs::read_to_string(root.join("manifest.json"))
        .map_err(err("read manifest (run `cargo xtask datasets`)"))?;
    let manifest: Manifest = serde_json::from_str(&text).map_err(err("parse manifest"))?;
    let t0 = Instant::now();
    let mut figs = Vec::new();
    let mut md = String::from("# Projector-camera artifact removal (thesis ch 5.5)\n\n");
    let _ = write!(
        md,
        "Generated by `cargo xtask tables` from `cargo xtask datasets`: captures of {}x{} camera pixels simulated by \
         `procam::reformation` (eq 5.1: display image of {}x{} projector pixels from the procedural scenes, pixelation with the given \
         fill factor, Gaussian projector defocus, albedo, ambient 10, gain 0.9, camera blur, noise, 8 bits), with the true centre of \
         every projector pixel and the artifact-free capture of eq 5.2 (whole cells lit, no blur, no noise) as ground truth. The \
         thesis has no error table for chapter 5 (its results are photographs); these are its experiments' analogues.\n\n\
         **Localisation**: true centres at least {BORDER} px inside the image are scored; a located centre within {MATCH_RADIUS} px \
         of a true one matches it. Detection: matched / true. RMSE: camera pixels over the matched pairs. Index: share of matched \
         centres whose lattice index differs from the projector's by the common offset (1 = every index right). \"thesis\": centroid of \
         the high-pixels (section 5.3.1) with its fixed search of 0.16–0.24 cycles/pixel; \"procam\": the default — lattice \
         frequency from the spectrum, phase-plane centre, local affine smoothing of the lattice and its completion \
         through projected pixels too dark to see (\"filled\": centres placed there); \"unsmoothed / quadratic\": procam's centres \
         without the smoothing and with its quadratic option (`LatticeConfig::quadratic_smoothing`, the CLI's `--curved`).\n\n\
         **Restoration**: RMSE (0..255) against the eq 5.2 capture over the whole image. \"captured\": the capture itself; \"low-pass\": \
         a Gaussian of {LOW_PASS_PERIODS} lattice periods; \"thesis\": 3 x 3 mean at each centroid, cells filled (textured scene: \
         high-pixels keep half their value); \"procam\": the default — cell values from the fit of the re-formation model, albedo \
         restored; \"texture 0\": the same without the albedo (`RestoreConfig::texture` 0, a uniform screen); \"K=2\": procam's projector virtualisation (scored against the same native-resolution target, so it shows what \
         the smoother cells cost or gain there). Fitted footprint: fill factor and blur (lattice periods) of the model fit; the truth's \
         blur is the projector and camera blur with the camera pixel's integration, sqrt(b_p² + b_c² + 1/12) / pitch (pitch at the image centre).\n\n",
        manifest.camera.1, manifest.camera.0, DISPLAY.1, DISPLAY.0
    );
    md += "| case | set-up | true centres | detection thesis / procam (filled) | centre RMSE px thesis / procam | unsmoothed / quadratic | index | ε captured | ε low-pass | ε thesis | ε procam | ε texture 0 | ε K=2 | footprint fill, blur (true) |\n";
    md += "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    for case in &manifest.cases {
        let dir = root.join(&case.name);
        let captured = load_grey(dir.join("captured.png")).map_err(err("load captured"))?;
        let ideal = load_grey(dir.join("ideal.png")).map_err(err("load ideal"))?;
        let truth = read_centres(&dir.join("centers.csv"))?;
        let dim = captured.dim();
        let ours = restore_capture(captured.view(), &ProcamConfig::default()).map_err(err("restore"))?;
        let thesis = restore_capture(captured.view(), &thesis_config(case.textured))
            .map_err(err("restore (thesis)"))?;
        let mut virt_cfg = ProcamConfig::default();
        virt_cfg.restore.virtualize = 2;
        let virt = restore_capture(captured.view(), &virt_cfg).map_err(err("restore (K=2)"))?;
        let acc = centre_accuracy(&ours.lattice.centres, &truth, dim, BORDER, MATCH_RADIUS)
            .map_err(err("accuracy"))?;
        let acc_t = centre_accuracy(&thesis.lattice.centres, &truth, dim, BORDER, MATCH_RADIUS)
            .map_err(err("accuracy"))?;
        // the lattice options on the same localisation: no smoothing, quadratic smoothing
        let lattice_rmse = |lc: LatticeConfig| -> Result<f64, String> {
            let l = index_lattice(&ours.localisation, &lc).map_err(err("lattice"))?;
            Ok(centre_accuracy(&l.centres, &truth, dim, BORDER, MATCH_RADIUS)
                .map_err(err("accuracy"))?
                .rmse)
        };
        let raw_rmse = lattice_rmse(LatticeConfig {
            smoothing_radius: 0,
            ..Default::default()
        })?;
        let quad_rmse = lattice_rmse(LatticeConfig {
            quadratic_smoothing: true,
            ..Default::default()
        })?;
        let flat_screen = restore(
            captured.view(),
            ours.localisation.high.view(),
            &ours.lattice,
            &RestoreConfig {
                texture: 0.0,
                ..Default::default()
            },
        )
        .map_err(err("restore (texture 0)"))?;
        let e = |a: &Image| rmse(a.view(), ideal.view()).map_err(err("rmse"));
        let (e_cap, e_low) = (e(&captured)?, e(&low_pass(&captured, ours.lattice.period)?)?);
        let (e_thesis, e_ours, e_virt) = (e(&thesis.image)?, e(&ours.image)?, e(&virt.image)?);
        let e_flat = e(&flat_screen.image)?;
        let fp = ours
            .footprint
            .map_or("–".to_string(), |f| format!("{:.2}, {:.3}", f.fill, f.blur));
        let true_blur =
            (case.projector_blur.powi(2) + case.camera_blur.powi(2) + 1.0 / 12.0).sqrt() / case.pitch;
        let _ = writeln!(
            md,
            "| {} | {} | {} | {:.3} / {:.3} ({}) | {:.3} / {:.3} | {raw_rmse:.3} / {quad_rmse:.3} | {:.3} | {e_cap:.2} | {e_low:.2} | {e_thesis:.2} | {e_ours:.2} | {e_flat:.2} | {e_virt:.2} | {fp} ({:.2}, {true_blur:.3}) |",
            case.name,
            case.what,
            acc.truth,
            acc_t.detection_rate(),
            acc.detection_rate(),
            ours.lattice.filled,
            acc_t.rmse,
            acc.rmse,
            acc.index_consistency,
            case.fill_factor
        );
        let key = |s: &str| format!("procam/{}/{s}", case.name);
        for (k, v) in [
            ("detection", acc.detection_rate()),
            ("centre_rmse", acc.rmse),
            ("centre_rmse_thesis", acc_t.rmse),
            ("index_consistency", acc.index_consistency),
            ("restored_over_captured", e_ours / e_cap),
            ("restored_over_thesis", e_ours / e_thesis),
        ] {
            figs.push(Figure {
                key: key(k),
                value: v,
            });
        }
    }
    let _ = write!(md, "\nRun time: {:.1} s.\n", t0.elapsed().as_secs_f64());
    Ok((md, figs))
}
