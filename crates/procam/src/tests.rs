//! End-to-end tests against simulated captures with a known projector lattice
//! (eq 5.1 through `reformation`), scored by `accuracy`.

use imaging::geometry::Transform;
use imaging::metrics::rmse;
use ndarray::{Array2, Array3, Axis};

use crate::accuracy::{CentreAccuracy, centre_accuracy};
use crate::error::Error;
use crate::lattice::Centre;
use crate::locate::CentreMethod;
use crate::pipeline::{ProcamConfig, restore_capture, restore_capture_color};
use crate::reformation::{Capture, ReformationConfig, simulate};
use crate::restore::CellValues;

/// A display image with edges and gradients: a checker of blocks plus a ramp.
fn display(rows: usize, cols: usize) -> Array2<f32> {
    Array2::from_shape_fn((rows, cols), |(j, i)| {
        let block = if (i / 9 + j / 7) % 2 == 0 { 60.0 } else { 0.0 };
        70.0 + block + 1.5 * i as f32 - 0.5 * j as f32
    })
}

fn capture(cfg: &ReformationConfig) -> Capture {
    simulate(display(60, 80).view(), None, cfg).unwrap()
}

/// Accuracy of the located centres, true centres at least 8 px inside the image.
fn accuracy(found: &[Centre], cap: &Capture, cfg: &ReformationConfig) -> CentreAccuracy {
    centre_accuracy(found, &cap.centres, cfg.camera_dim, 8.0, 2.0).unwrap()
}

fn err(a: &Array2<f32>, b: &Array2<f32>) -> f64 {
    rmse(a.view(), b.view()).unwrap()
}

#[test]
fn in_focus_lattice_is_located_to_a_tenth_of_a_pixel_and_indexed() {
    let cfg = ReformationConfig::default();
    let cap = capture(&cfg);
    let out = restore_capture(cap.captured.view(), &ProcamConfig::default()).unwrap();
    let acc = accuracy(&out.lattice.centres, &cap, &cfg);
    assert!(acc.detection_rate() > 0.99, "{acc:?}");
    assert!(acc.rmse < 0.12 && acc.max_error < 1.0, "{acc:?}");
    assert_eq!(acc.index_consistency, 1.0, "{acc:?}");
    // no ghosts: every located centre is a true one (checked over the whole image)
    let all = centre_accuracy(&out.lattice.centres, &cap.centres, cfg.camera_dim, 0.0, 2.0).unwrap();
    assert!(all.found - all.matched <= all.truth / 100, "{all:?}");
    // the lattice index is the projector's up to one offset, i along x and j along y
    let c = out.lattice.centres.first().unwrap();
    let right = out.lattice.get(c.i + 1, c.j).unwrap();
    let below = out.lattice.get(c.i, c.j + 1).unwrap();
    assert!(right.x - c.x > 4.0 && (below.y - c.y) > 4.0);
}

#[test]
fn phase_plane_centre_is_more_accurate_than_the_centroid() {
    let cfg = ReformationConfig::default();
    let cap = capture(&cfg);
    let run = |centre| {
        let mut pc = ProcamConfig::default();
        pc.locate.centre = centre;
        let out = restore_capture(cap.captured.view(), &pc).unwrap();
        accuracy(&out.lattice.centres, &cap, &cfg).rmse
    };
    let (plane, centroid) = (run(CentreMethod::PhasePlane), run(CentreMethod::Centroid));
    assert!(
        plane < 0.7 * centroid,
        "phase plane {plane} vs centroid {centroid}"
    );
}

#[test]
fn defocused_noisy_and_tilted_lattices_are_located() {
    // a tilted plane: the lattice seen through a homography (pitch 4.3 to 5.6 px)
    let tilt = Transform::from_matrix([[5.0, 0.3, 6.0], [-0.2, 4.8, 5.0], [4e-4, 3e-4, 1.0]]).unwrap();
    for cfg in [
        ReformationConfig {
            projector_blur: 1.2,
            ..Default::default()
        },
        ReformationConfig {
            noise_sigma: 5.0,
            ..Default::default()
        },
        ReformationConfig {
            projector_to_camera: tilt,
            ..Default::default()
        },
    ] {
        let cap = capture(&cfg);
        let out = restore_capture(cap.captured.view(), &ProcamConfig::default()).unwrap();
        let acc = accuracy(&out.lattice.centres, &cap, &cfg);
        assert!(acc.detection_rate() > 0.98 && acc.rmse < 0.2, "{cfg:?}: {acc:?}");
        assert!(acc.index_consistency > 0.99, "{cfg:?}: {acc:?}");
    }
}

#[test]
fn model_fit_restores_better_than_the_centre_window_mean() {
    for blur in [0.5, 1.0] {
        let cfg = ReformationConfig {
            projector_blur: blur,
            ..Default::default()
        };
        let cap = capture(&cfg);
        let model = restore_capture(cap.captured.view(), &ProcamConfig::default()).unwrap();
        let mut pc = ProcamConfig::default();
        pc.restore.values = CellValues::CentreWindow { radius: 1 };
        let window = restore_capture(cap.captured.view(), &pc).unwrap();
        let (m, w, c) = (
            err(&model.image, &cap.ideal),
            err(&window.image, &cap.ideal),
            err(&cap.captured, &cap.ideal),
        );
        assert!(w < 0.7 * c, "blur {blur}: window {w} vs captured {c}");
        assert!(m < 0.6 * w, "blur {blur}: model {m} vs window {w}");
        // the fill factor is fitted up to a footprint blur of 0.2 periods (here 0.1
        // and 0.2: blur / pitch with the camera pixel's integration)
        let fp = model.footprint.unwrap();
        assert!((fp.fill - cfg.fill_factor).abs() <= 0.026, "blur {blur}: {fp:?}");
    }
}

/// The ideal capture integrates each camera pixel's area, so pixels on cell borders
/// see two cells: the restoration that integrates the same way is closer to it than
/// the one that takes each pixel's centre (measured: 3.6 % at 4.5 pixels per period,
/// 4.8 % at 6).
#[test]
fn camera_pixels_on_cell_borders_get_the_cells_mean() {
    let (s, c) = 0.1f64.sin_cos();
    for pitch in [4.5, 6.0] {
        let cfg = ReformationConfig {
            projector_to_camera: Transform::affine(pitch * c, -pitch * s, pitch * s, pitch * c, 7.3, 4.6),
            ..Default::default()
        };
        let cap = capture(&cfg);
        let run = |samples: usize| {
            let mut pc = ProcamConfig::default();
            pc.restore.pixel_samples = samples;
            err(
                &restore_capture(cap.captured.view(), &pc).unwrap().image,
                &cap.ideal,
            )
        };
        let (centre, area) = (run(1), run(4));
        assert!(
            area < 0.98 * centre,
            "pitch {pitch}: area {area} vs centre {centre}"
        );
    }
}

#[test]
fn virtualised_projector_approaches_a_finer_one() {
    // the projector shows a smooth image at its resolution; the target is the capture of
    // the same content through a projector with twice the pixels per side
    let content = |x: f64, y: f64| 120.0 + 60.0 * (0.09 * x).sin() * (0.07 * y + 0.5).cos() + 0.6 * x;
    let lr = Array2::from_shape_fn((60, 80), |(j, i)| content(i as f64, j as f64) as f32);
    let hr = Array2::from_shape_fn((120, 160), |(j, i)| {
        content((i as f64 - 0.5) / 2.0, (j as f64 - 0.5) / 2.0) as f32
    });
    let cfg = ReformationConfig::default();
    let cap = simulate(lr.view(), None, &cfg).unwrap();
    // fine projector: pixel (I, J) sits at projector coordinates ((I + 0.5) / 2 - 0.5, ...)
    let half = Transform::affine(0.5, 0.0, 0.0, 0.5, -0.25, -0.25);
    let fine = ReformationConfig {
        projector_to_camera: cfg.projector_to_camera.compose(&half),
        ..cfg.clone()
    };
    let target = simulate(hr.view(), None, &fine).unwrap().ideal;
    // the spatial structure virtualisation is about: inside the projection, brightness
    // offset (the fill-factor and ambient estimate, the same for both) removed
    let inner = |a: &Array2<f32>| a.slice(ndarray::s![20..220, 20..300]).to_owned();
    let structure_err = |a: &Array2<f32>| {
        let d = inner(a) - inner(&target);
        let mean = d.mean().unwrap_or(0.0);
        (d.mapv(|v| (v - mean).powi(2)).mean().unwrap_or(0.0) as f64).sqrt()
    };
    let run = |k| {
        let mut pc = ProcamConfig::default();
        pc.restore.virtualize = k;
        // a uniform screen: the albedo estimate would take up part of the sub-cell detail
        pc.restore.texture = 0.0;
        structure_err(&restore_capture(cap.captured.view(), &pc).unwrap().image)
    };
    let (plain, virt) = (run(1), run(2));
    // the cell values' own errors dominate; interpolating between them still helps
    assert!(virt < 0.98 * plain, "virtualised {virt} vs plain {plain}");
}

#[test]
fn textured_scene_keeps_its_texture() {
    let cfg = ReformationConfig::default();
    let scene = imaging::scenes::render(imaging::scenes::Scene::Foliage, cfg.camera_dim, 5).unwrap();
    let albedo = scene.mapv(|v| 0.35 + 0.6 * v / 255.0);
    let cap = simulate(display(60, 80).view(), Some(albedo.view()), &cfg).unwrap();
    let run = |t| {
        let mut pc = ProcamConfig::default();
        pc.restore.texture = t;
        restore_capture(cap.captured.view(), &pc).unwrap()
    };
    let (flat, textured) = (run(0.0), run(1.0));

    let acc = accuracy(&textured.lattice.centres, &cap, &cfg);
    assert!(
        acc.detection_rate() > 0.97 && acc.index_consistency > 0.99,
        "{acc:?}"
    );
    let (e_flat, e_tex, e_cap) = (
        err(&flat.image, &cap.ideal),
        err(&textured.image, &cap.ideal),
        err(&cap.captured, &cap.ideal),
    );
    assert!(
        e_tex < 0.9 * e_flat && e_tex < 0.5 * e_cap,
        "textured {e_tex}, flat {e_flat}, captured {e_cap}"
    );
}

#[test]
fn unlit_region_gets_no_centres_and_keeps_its_pixels() {
    let cfg = ReformationConfig::default();
    let mut disp = display(60, 80);
    disp.slice_mut(ndarray::s![20..40, 25..55]).fill(0.0);
    let cap = simulate(disp.view(), None, &cfg).unwrap();
    let out = restore_capture(cap.captured.view(), &ProcamConfig::default()).unwrap();
    let to_cam = |i: f64, j: f64| cfg.projector_to_camera.apply(i, j).unwrap();
    let (a, b) = (to_cam(27.0, 22.0), to_cam(52.0, 37.0));
    let inside = out
        .lattice
        .centres
        .iter()
        .filter(|c| {
            let p = cfg
                .projector_to_camera
                .inverse()
                .unwrap()
                .apply(c.x, c.y)
                .unwrap();
            p.0 > 27.0 && p.0 < 52.0 && p.1 > 22.0 && p.1 < 37.0
        })
        .count();
    assert_eq!(inside, 0, "centres inside the unlit rectangle {a:?}..{b:?}");
    let acc = accuracy(&out.lattice.centres, &cap, &cfg);
    assert!(acc.index_consistency == 1.0, "{acc:?}");
}

#[test]
fn colour_capture_restores_every_channel_through_one_lattice() {
    let cfg = ReformationConfig::default();
    let base = display(60, 80);
    let planes: Vec<Capture> = [1.0f32, 0.7, 0.4]
        .iter()
        .map(|&g| simulate(base.mapv(|v| v * g).view(), None, &cfg).unwrap())
        .collect();
    let (h, w) = cfg.camera_dim;
    let mut rgb = Array3::<f32>::zeros((h, w, 3));
    for (k, p) in planes.iter().enumerate() {
        rgb.index_axis_mut(Axis(2), k).assign(&p.captured);
    }
    let out = restore_capture_color(rgb.view(), &ProcamConfig::default()).unwrap();
    assert_eq!(out.image.dim(), (h, w, 3));
    assert_eq!(out.ambient.len(), 3);
    for (k, p) in planes.iter().enumerate() {
        let ch = out.image.index_axis(Axis(2), k).to_owned();
        assert!(
            err(&ch, &p.ideal) < 0.3 * err(&p.captured, &p.ideal),
            "channel {k}"
        );
    }
}

#[test]
fn bad_input_is_a_typed_error() {
    let pc = ProcamConfig::default();
    assert!(matches!(
        restore_capture(Array2::<f32>::zeros((0, 0)).view(), &pc),
        Err(Error::Empty { .. } | Error::LocalPhase(_))
    ));
    let mut nan = Array2::from_elem((64, 64), 100.0f32);
    nan[[3, 5]] = f32::NAN;
    assert!(matches!(
        restore_capture(nan.view(), &pc),
        Err(Error::NonFinite { x: 5, y: 3, .. })
    ));
    let flat = Array2::from_elem((64, 64), 100.0f32);
    assert!(matches!(
        restore_capture(flat.view(), &pc),
        Err(Error::NoLattice(_))
    ));
    let mut bad = ProcamConfig::default();
    bad.restore.virtualize = 0;
    let cap = capture(&ReformationConfig::default());
    assert!(matches!(
        restore_capture(cap.captured.view(), &bad),
        Err(Error::InvalidParameter {
            name: "virtualize",
            ..
        })
    ));
    let mut bad = ProcamConfig::default();
    bad.restore.pixel_samples = 0;
    assert!(matches!(
        restore_capture(cap.captured.view(), &bad),
        Err(Error::InvalidParameter {
            name: "pixel_samples",
            ..
        })
    ));
    let mut bad = ProcamConfig::default();
    bad.locate.high_phase = 4.0;
    assert!(restore_capture(cap.captured.view(), &bad).is_err());
    let tiny = Array3::<f32>::zeros((0, 4, 3));
    assert!(restore_capture_color(tiny.view(), &pc).is_err());
}

#[test]
fn accuracy_ignores_the_index_offset() {
    let truth: Vec<Centre> = (0..10)
        .flat_map(|j| {
            (0..10).map(move |i| Centre {
                x: 5.0 * i as f64 + 3.0,
                y: 5.0 * j as f64 + 3.0,
                i,
                j,
            })
        })
        .collect();
    let found: Vec<Centre> = truth
        .iter()
        .map(|c| Centre {
            x: c.x + 0.1,
            i: c.i + 7,
            j: c.j - 2,
            ..*c
        })
        .collect();
    let acc = centre_accuracy(&found[..50], &truth, (60, 60), 0.0, 1.0).unwrap();
    assert_eq!((acc.truth, acc.found, acc.matched), (100, 50, 50));
    assert!(
        (acc.rmse - 0.1).abs() < 1e-9
            && acc.index_consistency == 1.0
            && (acc.detection_rate() - 0.5).abs() < 1e-12
    );
    assert!(centre_accuracy(&found, &truth, (60, 60), 0.0, 0.0).is_err());
}

#[test]
fn other_lattice_scales_are_found_from_the_spectrum() {
    for pitch in [3.5, 9.0] {
        let cfg = ReformationConfig {
            projector_to_camera: Transform::affine(pitch, -0.1 * pitch, 0.1 * pitch, pitch, 5.3, 4.1),
            ..Default::default()
        };
        let (rows, cols) = ((240.0 / pitch) as usize + 2, (320.0 / pitch) as usize + 2);
        let cap = simulate(display(rows, cols).view(), None, &cfg).unwrap();
        let out = restore_capture(cap.captured.view(), &ProcamConfig::default()).unwrap();
        let acc = accuracy(&out.lattice.centres, &cap, &cfg);
        // the error scales with the lattice: a fortieth of a period
        assert!(
            acc.detection_rate() > 0.98 && acc.rmse < 0.025 * pitch && acc.index_consistency > 0.99,
            "pitch {pitch}: {acc:?}"
        );
        assert!(
            (out.lattice.period - pitch * 1.005).abs() < 0.05 * pitch,
            "pitch {pitch}: period {}",
            out.lattice.period
        );
        assert!(
            err(&out.image, &cap.ideal) < 0.4 * err(&cap.captured, &cap.ideal),
            "pitch {pitch}"
        );
        // the thesis's fixed search (4-6 px per projector pixel) does not see the 9 px lattice
        if pitch > 8.0 {
            let mut fixed = ProcamConfig::default();
            fixed.locate.frequency = crate::locate::FrequencySearch::Fixed;
            let found = restore_capture(cap.captured.view(), &fixed)
                .map(|o| accuracy(&o.lattice.centres, &cap, &cfg).detection_rate())
                .unwrap_or(0.0);
            assert!(found < 0.9, "fixed search found {found}");
        }
    }
}

#[test]
fn quadratic_smoothing_follows_a_curved_screen() {
    let cfg = ReformationConfig {
        distortion: 0.25,
        camera_dim: (300, 400),
        ..Default::default()
    };
    let cap = simulate(display(70, 90).view(), None, &cfg).unwrap();
    let run = |quadratic| {
        let mut pc = ProcamConfig::default();
        pc.lattice.quadratic_smoothing = quadratic;
        accuracy(
            &restore_capture(cap.captured.view(), &pc).unwrap().lattice.centres,
            &cap,
            &cfg,
        )
        .rmse
    };
    let (affine, quadratic) = (run(false), run(true));
    assert!(
        quadratic < 0.95 * affine,
        "quadratic {quadratic} vs affine {affine}"
    );
}
