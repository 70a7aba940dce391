//! Zoom-lens calibration experiments of thesis section 4.4 (Fig 4.5, Table 4.1) on
//! simulated checkerboard captures through two thin-lens zooms with known profiles.
//!
//! `generate` writes `datasets/generated/lens/`: focus sweeps of a checkerboard at
//! five distances and seven zoom positions for an 18–55 mm and a 28–105 mm lens (the
//! thesis's pair), `captures.csv` in the CLI's format (`file,distance,zoom,focus,lens`)
//! and `manifest.json` with the lenses' parameters (the ground truth). `tables`
//! calibrates them with `zoomlens-calib` and writes `docs/results/lens.md`.

use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use imaging::io::{BitDepth, load_grey, save_grey};
use serde::{Deserialize, Serialize};
use zoomlens_calib::calibration::{CalibrationConfig, Capture, LensCalibration};
use zoomlens_calib::focus::FocusMethod;
use zoomlens_calib::lens::ThinLensZoom;
use zoomlens_calib::plan::{LensSetting, ZoomSystem, calibrate_system};
use zoomlens_calib::target::{CaptureConfig, render_capture};

use crate::bounds::Figure;

/// Capture size (rows, cols).
const DIM: (usize, usize) = (240, 320);
/// Board distances, metres (3.3–13 ft; the thesis calibrates at 2–14 ft).
const DISTANCES: [f64; 5] = [1.0, 1.5, 2.0, 3.0, 4.0];
/// Zoom positions per lens, evenly over the motor range.
const ZOOM_POSITIONS: usize = 7;
/// Captures per focus sweep, and their spacing in focus motor steps.
const SWEEP_LEN: usize = 7;
const SWEEP_STEP: f64 = 12.0;
/// Metres per foot, for the thesis's distance unit.
const M_PER_FT: f64 = 0.3048;

fn err<E: std::fmt::Display>(what: &'static str) -> impl Fn(E) -> String {
    move |e| format!("lens {what}: {e}")
}

#[derive(Debug, Serialize, Deserialize)]
struct LensRecord {
    name: String,
    lens: ThinLensZoom,
}

#[derive(Debug, Serialize, Deserialize)]
struct Manifest {
    capture: CaptureConfig,
    sweep_step: f64,
    lenses: Vec<LensRecord>,
}

fn lenses() -> Vec<LensRecord> {
    vec![
        LensRecord {
            name: "18-55 mm".into(),
            lens: ThinLensZoom::default(),
        },
        LensRecord {
            name: "28-105 mm".into(),
            lens: ThinLensZoom::tele(),
        },
    ]
}

fn zoom_positions(lens: &ThinLensZoom) -> Vec<f64> {
    (0..ZOOM_POSITIONS)
        .map(|k| (lens.zoom_steps * k as f64 / (ZOOM_POSITIONS - 1) as f64).round())
        .collect()
}

/// A fixed pseudo-random fraction in `[-0.5, 0.5)` per sweep, so the sweeps sit
/// off-centre around the sharp setting in no regular way.
fn sweep_offset(k: u64) -> f64 {
    let h = k.wrapping_mul(0x9E37_79B9_7F4A_7C15).rotate_left(17) ^ 0xD1B5_4A32_D192_ED03;
    (h >> 11) as f64 / (1u64 << 53) as f64 - 0.5
}

/// Writes the lens data set under `out_dir/lens/`.
pub fn generate(out_dir: &Path) -> Result<(), String> {
    let root = out_dir.join("lens");
    let _ = std::fs::remove_dir_all(&root);
    let capture = CaptureConfig {
        dim: DIM,
        ..CaptureConfig::default()
    };
    let mut csv = String::from("file,distance,zoom,focus,lens\n");
    let mut n = 0u64;
    let records = lenses();
    for (l, rec) in records.iter().enumerate() {
        let dir = root.join(format!("lens{l}"));
        std::fs::create_dir_all(&dir).map_err(err("mkdir"))?;
        for &d in &DISTANCES {
            for z in zoom_positions(&rec.lens) {
                let sharp = rec.lens.focus_position(z, d).map_err(err("focus"))?;
                n += 1;
                let start =
                    (sharp - SWEEP_STEP * (SWEEP_LEN / 2) as f64 + SWEEP_STEP * sweep_offset(n)).round();
                for k in 0..SWEEP_LEN {
                    let t = start + SWEEP_STEP * k as f64;
                    let cfg = CaptureConfig {
                        seed: 1000 * n + k as u64,
                        ..capture
                    };
                    let img = render_capture(&rec.lens, &cfg, d, z, t).map_err(err("render"))?;
                    let name = format!("lens{l}/d{d}_z{z}_t{t}.png");
                    save_grey(root.join(&name), img.view(), BitDepth::Eight).map_err(err("save"))?;
                    let _ = writeln!(csv, "{name},{d},{z},{t},{l}");
                }
            }
        }
    }
    std::fs::write(root.join("captures.csv"), csv).map_err(err("write captures.csv"))?;
    let manifest = Manifest {
        capture,
        sweep_step: SWEEP_STEP,
        lenses: records,
    };
    let json = serde_json::to_string_pretty(&manifest).map_err(err("manifest"))?;
    std::fs::write(root.join("manifest.json"), json).map_err(err("write manifest"))
}

/// Reads `captures.csv` (the generator's own columns, in its order) and the images.
fn read_captures(root: &Path, n_lenses: usize) -> Result<Vec<Vec<Capture>>, String> {
    let text = std::fs::read_to_string(root.join("captures.csv")).map_err(err("read captures.csv"))?;
    let mut out: Vec<Vec<Capture>> = (0..n_lenses).map(|_| Vec::new()).collect();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let [file, d, z, t, l] = f[..] else {
            return Err(format!("lens captures.csv: bad line {line:?}"));
        };
        let num = |v: &str| v.parse::<f64>().map_err(err("parse captures.csv"));
        let lens: usize = l.parse().map_err(err("parse lens index"))?;
        let image = load_grey(root.join(file)).map_err(err("load capture"))?;
        out.get_mut(lens)
            .ok_or_else(|| format!("lens captures.csv: lens {lens} not in the manifest"))?
            .push(Capture {
                distance_m: num(d)?,
                zoom: num(z)?,
                focus: num(t)?,
                image,
            });
    }
    Ok(out)
}

/// RMS and maximum of `|v|`.
fn rms_max(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let rms = (v.iter().map(|x| x * x).sum::<f64>() / n).sqrt();
    (rms, v.iter().fold(0.0f64, |m, x| m.max(x.abs())))
}

/// Errors of a calibration's samples against the truth: magnification (%), focus
/// (motor steps).
fn sample_errors(cal: &LensCalibration, lens: &ThinLensZoom) -> Result<(Vec<f64>, Vec<f64>), String> {
    let mut em = Vec::new();
    let mut ef = Vec::new();
    for s in &cal.samples {
        let m = lens
            .relative_magnification(s.distance_m, s.zoom)
            .map_err(err("truth"))?;
        em.push(100.0 * (s.magnification / m - 1.0));
        ef.push(s.focus - lens.focus_position(s.zoom, s.distance_m).map_err(err("truth"))?);
    }
    Ok((em, ef))
}

/// Defocus blur (pixels, in quadrature over the lens's own) of a focus error.
fn added_blur(lens: &ThinLensZoom, d: f64, z: f64, focus: f64) -> Result<f64, String> {
    let b = lens.blur_px(d, z, focus).map_err(err("blur"))?;
    Ok((b * b - lens.focused_blur_px.powi(2)).max(0.0).sqrt())
}

/// The procedures compared: ours and the thesis's.
fn procedures() -> Vec<(&'static str, &'static str, CalibrationConfig)> {
    let ours = CalibrationConfig::default();
    let mut thesis = CalibrationConfig {
        breathing_correction: false,
        chained: false,
        ..CalibrationConfig::default()
    };
    thesis.focus.method = FocusMethod::Sharpest;
    // the direct registration must span the whole zoom range (up to 3.75x)
    // and accept the small overlap of the base image with a 3.75x capture
    thesis.scale.max_log_scale = 1.5;
    thesis.scale.register.gd.min_overlap = 0.05;
    let mut three_point = CalibrationConfig::default();
    three_point.focus.method = FocusMethod::ThreePoint;
    vec![
        ("calibrated", "zoomlens-calib (default)", ours),
        (
            "no_breathing",
            "without the breathing correction",
            CalibrationConfig {
                breathing_correction: false,
                ..CalibrationConfig::default()
            },
        ),
        (
            "three_point",
            "focus by a 3-point parabola through E",
            three_point,
        ),
        (
            "thesis",
            "thesis: every zoom registered to the base, sharpest capture's focus, no breathing correction",
            thesis,
        ),
    ]
}

/// Runs the experiments; returns the markdown and the figures.
pub fn tables(gen_dir: &Path) -> Result<(String, Vec<Figure>), String> {
    let root = gen_dir.join("lens");
    let text = std::fs::read_to_string(root.join("manifest.json"))
        .map_err(err("read manifest (run `cargo xtask datasets`)"))?;
    let manifest: Manifest = serde_json::from_str(&text).map_err(err("parse manifest"))?;
    let truth: Vec<ThinLensZoom> = manifest.lenses.iter().map(|r| r.lens).collect();
    let captures = read_captures(&root, truth.len())?;
    let t0 = Instant::now();
    let mut figs = Vec::new();
    let mut fig = |key: String, value: f64| figs.push(Figure { key, value });
    let mut md = String::from("# Zoom-lens calibration (thesis section 4.4)\n\n");
    let _ = write!(
        md,
        "Generated by `cargo xtask tables` from `cargo xtask datasets`: {}x{} captures of a checkerboard (25 mm squares, \
         grey 40/210, noise σ {}) simulated by `zoomlens_calib::target` through two thin-lens zooms with known profiles \
         (`zoomlens_calib::lens::ThinLensZoom`: {} — the thesis's pair; zoom motor 0–1000, 100 focus steps per mm of lens \
         extension, f/4, 0.02 mm pixels, 0.5 px lens blur, principal point drifting by 2–3 px over the zoom, focus breathing). \
         At each of the distances {:?} m and {} zoom positions, a focus sweep of {} captures {} motor steps apart, placed \
         off-centre around the sharp setting (focus positions whole motor steps). The thesis gives plots of its two lenses' \
         profiles (Fig 4.5) and their coupling (Table 4.1) but no accuracy figures; these are measured against the simulator's \
         truth. Magnification: relative to the smallest zoom at the same distance, both in focus (error in %). Focus: the \
         in-focus motor position (error in steps; 1 step moves the sensor 0.01 mm: a defocus disc of 0.125 px).\n\n",
        manifest.capture.dim.1,
        manifest.capture.dim.0,
        manifest.capture.noise_sigma,
        manifest
            .lenses
            .iter()
            .map(|r| r.name.as_str())
            .collect::<Vec<_>>()
            .join(" and "),
        DISTANCES,
        ZOOM_POSITIONS,
        SWEEP_LEN,
        manifest.sweep_step
    );

    // 1. the sweeps' measurements under each procedure
    md += "## Measured samples (each sweep's in-focus position and magnification)\n\n";
    md += "| lens | procedure | magnification error RMS / max % | focus error RMS / max steps | max focus error as defocus blur px |\n";
    md += "|---|---|---|---|---|\n";
    let mut system: Option<ZoomSystem> = None;
    let mut rms = std::collections::BTreeMap::<(&str, usize), (f64, f64)>::new();
    for (key, what, cfg) in procedures() {
        let sys = calibrate_system(&captures, &cfg).map_err(err("calibrate"))?;
        for (l, (cal, lens)) in sys.lenses.iter().zip(&truth).enumerate() {
            let (em, ef) = sample_errors(cal, lens)?;
            let (m_rms, m_max) = rms_max(&em);
            let (f_rms, f_max) = rms_max(&ef);
            let worst = cal
                .samples
                .iter()
                .zip(&ef)
                .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
                .map(|(s, e)| {
                    let t = lens.focus_position(s.zoom, s.distance_m).unwrap_or(f64::NAN) + e;
                    added_blur(lens, s.distance_m, s.zoom, t)
                })
                .transpose()?
                .unwrap_or(f64::NAN);
            let _ = writeln!(
                md,
                "| {} | {what} | {m_rms:.3} / {m_max:.3} | {f_rms:.2} / {f_max:.2} | {worst:.2} |",
                manifest.lenses[l].name
            );
            fig(format!("lens/lens{l}/{key}/magnification_rms_pct"), m_rms);
            fig(format!("lens/lens{l}/{key}/magnification_max_pct"), m_max);
            fig(format!("lens/lens{l}/{key}/focus_rms_steps"), f_rms);
            rms.insert((key, l), (m_rms, f_rms));
        }
        if key == "calibrated" {
            system = Some(sys);
        }
    }
    let system = system.ok_or("lens: the default procedure did not run")?;
    // what the breathing correction and the focus interpolation gain
    for l in 0..truth.len() {
        let get = |k: &str| rms.get(&(k, l)).copied().unwrap_or((f64::NAN, f64::NAN));
        let (ours, plain, thesis) = (get("calibrated"), get("no_breathing"), get("thesis"));
        fig(format!("lens/lens{l}/breathing_gain"), plain.0 / ours.0);
        fig(format!("lens/lens{l}/focus_gain_vs_thesis"), thesis.1 / ours.1);
        fig(
            format!("lens/lens{l}/magnification_gain_vs_thesis"),
            thesis.0 / ours.0,
        );
    }

    // 2. the fitted profiles between the samples, and the distance from focus
    md += "\n## Fitted profiles on a dense grid (zoom every 50 steps, distance every 0.25 m, 1–4 m)\n\n";
    md += "Polynomial surfaces of degree 4 in zoom and 2 in 1/d (`Surface`), for `ln M(d, z)` and `F(z, d)`. Distance from focus: \
           `d = F_z⁻¹(t)` with `t` the true in-focus position rounded to a whole step, as a user's camera would report it.\n\n";
    md += "| lens | M error RMS / max % | F error RMS / max steps | distance from focus error RMS %, zoom 0 / mid / max |\n";
    md += "|---|---|---|---|\n";
    for (l, (cal, lens)) in system.lenses.iter().zip(&truth).enumerate() {
        let (mut em, mut ef) = (Vec::new(), Vec::new());
        let mut ed: [Vec<f64>; 3] = Default::default();
        let zooms: Vec<f64> = (0..=20).map(|k| 50.0 * k as f64).collect();
        for &z in &zooms {
            for k in 0..=12 {
                let d = 1.0 + 0.25 * k as f64;
                let m = cal.magnification(d, z).map_err(err("profile"))?;
                em.push(100.0 * (m / lens.relative_magnification(d, z).map_err(err("truth"))? - 1.0));
                let t_true = lens.focus_position(z, d).map_err(err("truth"))?;
                ef.push(cal.focus_position(z, d).map_err(err("profile"))? - t_true);
                let slot = match z as i64 {
                    0 => Some(0),
                    500 => Some(1),
                    1000 => Some(2),
                    _ => None,
                };
                if let Some(s) = slot {
                    let d_hat = cal
                        .distance_from_focus(z, t_true.round())
                        .map_err(err("distance"))?;
                    ed[s].push(100.0 * (d_hat / d - 1.0));
                }
            }
        }
        let (m_rms, m_max) = rms_max(&em);
        let (f_rms, f_max) = rms_max(&ef);
        let d_rms: Vec<f64> = ed.iter().map(|v| rms_max(v).0).collect();
        let _ = writeln!(
            md,
            "| {} | {m_rms:.3} / {m_max:.3} | {f_rms:.2} / {f_max:.2} | {:.1} / {:.1} / {:.1} |",
            manifest.lenses[l].name, d_rms[0], d_rms[1], d_rms[2]
        );
        fig(format!("lens/lens{l}/profile/magnification_max_pct"), m_max);
        fig(format!("lens/lens{l}/profile/focus_rms_steps"), f_rms);
        fig(format!("lens/lens{l}/profile/distance_rms_pct_tele"), d_rms[2]);
    }

    // 3. Fig 4.5 analogue: the measured profiles
    for (l, (cal, lens)) in system.lenses.iter().zip(&truth).enumerate() {
        let zooms = zoom_positions(lens);
        let _ = writeln!(
            md,
            "\n## Fig 4.5 analogue, {}: magnification M(d, z) and focus F(z, d), measured (true)\n",
            manifest.lenses[l].name
        );
        md += "| distance m (ft) |";
        for z in &zooms {
            let _ = write!(md, " z {z} |");
        }
        md += "\n|---|";
        md += &"---|".repeat(zooms.len());
        md += "\n";
        for &d in &DISTANCES {
            let _ = write!(md, "| {d} ({:.1}) |", d / M_PER_FT);
            for &z in &zooms {
                let s = cal.samples.iter().find(|s| s.distance_m == d && s.zoom == z);
                match s {
                    Some(s) => {
                        let m = lens.relative_magnification(d, z).map_err(err("truth"))?;
                        let t = lens.focus_position(z, d).map_err(err("truth"))?;
                        let _ = write!(md, " {:.4} ({m:.4}); {:.1} ({t:.1}) |", s.magnification, s.focus);
                    }
                    None => md += " – |",
                }
            }
            md += "\n";
        }
    }

    // 4. Table 4.1 analogue: the coupling of the two lenses
    md += "\n## Table 4.1 analogue: coupling (28–105 mm at its smallest zoom relative to 18–55 mm at its smallest)\n\n";
    md += "| distance m (ft) | measured | true | error % |\n|---|---|---|---|\n";
    let mut coupling_errors = Vec::new();
    if let Some(c) = system.couplings.first() {
        for (&d, &m) in c.distances_m.iter().zip(&c.magnification) {
            let abs = |lens: &ThinLensZoom| -> Result<f64, String> {
                let t = lens.focus_position(0.0, d).map_err(err("truth"))?;
                lens.magnification(d, 0.0, t).map_err(err("truth"))
            };
            let t = abs(&truth[1])? / abs(&truth[0])?;
            let e = 100.0 * (m / t - 1.0);
            coupling_errors.push(e);
            let _ = writeln!(md, "| {d} ({:.1}) | {m:.4} | {t:.4} | {e:+.3} |", d / M_PER_FT);
        }
    }
    md += "\nThesis Table 4.1 (its lenses, distances 2–14 ft): 1.5617, 1.5755, 1.5695, 1.5724, 1.5770, 1.5898, 1.5832.\n";
    fig("lens/coupling/max_error_pct".into(), rms_max(&coupling_errors).1);

    // 5. the right-zoom setting
    md += "\n## Setting the right zoom: requests from the 18–55 mm lens, scored through the true lens\n\n";
    md += "Current image: zoom `z_i`, focused on a board at `d` (focus rounded to a whole step; distances between the calibrated \
           ones). Plan: `d = F⁻¹(t_i)`, `z_f = M_d⁻¹(m M(d, z_i))`, `t_f = F(z_f, d)`, on the tele lens through the coupling when the \
           wide one cannot reach `m`. Reached: the true magnification at the planned lens, zoom and focus relative to the current image. \
           Blur: the planned focus's defocus blur (px, over the lens's own). The distance comes from the current focus, which \
           at the wide end is coarse: at 18 mm one focus step spans about 5 % of the distance at 3.5 m, and the tele lens's \
           focus, set for that distance, then blurs by a few tenths of a pixel.\n\n";
    md += "| d m | z_i | m | estimated d | lens | zoom | focus | reached | error % | blur px |\n|---|---|---|---|---|---|---|---|---|---|\n";
    let (mut plan_err, mut plan_blur, mut failed) = (Vec::new(), Vec::new(), 0usize);
    for &d in &[1.2, 2.5, 3.5] {
        for (z_i, ms) in [(0.0, [1.5, 2.5, 4.0, 5.5]), (400.0, [0.8, 1.5, 2.5, 3.2])] {
            let t_i = truth[0].focus_position(z_i, d).map_err(err("truth"))?.round();
            let here = truth[0].magnification(d, z_i, t_i).map_err(err("truth"))?;
            for m in ms {
                match system.plan(
                    0,
                    LensSetting {
                        zoom: z_i,
                        focus: t_i,
                    },
                    m,
                ) {
                    Ok(p) => {
                        let lens = &truth[p.lens];
                        let (z, t) = (p.setting.zoom, p.setting.focus);
                        let reached = lens.magnification(d, z, t).map_err(err("truth"))? / here;
                        let e = 100.0 * (reached / m - 1.0);
                        let b = added_blur(lens, d, z, t)?;
                        plan_err.push(e);
                        plan_blur.push(b);
                        let _ = writeln!(
                            md,
                            "| {d} | {z_i} | {m} | {:.3} | {} | {z:.1} | {t:.1} | {reached:.4} | {e:+.3} | {b:.2} |",
                            p.distance_m, p.lens
                        );
                    }
                    Err(e) => {
                        failed += 1;
                        let _ = writeln!(md, "| {d} | {z_i} | {m} | – | – | – | – | – | {e} | – |");
                    }
                }
            }
        }
    }
    let (e_rms, e_max) = rms_max(&plan_err);
    let (_, b_max) = rms_max(&plan_blur);
    let _ = writeln!(
        md,
        "\nReached magnification error RMS {e_rms:.3} %, max {e_max:.3} %; largest defocus blur {b_max:.2} px; {failed} requests not planned.\n"
    );
    fig("lens/plan/magnification_max_pct".into(), e_max);
    fig("lens/plan/blur_max_px".into(), b_max);
    fig("lens/plan/failed".into(), failed as f64);
    let _ = writeln!(md, "Tables computed in {:.1} s.", t0.elapsed().as_secs_f64());
    Ok((md, figs))
}
