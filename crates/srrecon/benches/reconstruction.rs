//! Speed of multi-frame reconstruction (issue targets: 8 frames of 128x96 at x2.2 in
//! <= 0.3 s; 8 frames of 512x512 at x2 in <= 5 s, registration included), for the
//! thesis's default (unregularised robust L1) and for the recommended reconstruction
//! (`ReconstructionConfig::recommended()`, the CLI's default: regularised MAP with
//! per-frame illumination compensation), and the recommended reconstruction with blind per-frame blur fields (`ReconstructionConfig::blur_field`)
//! or with its BTV constant cross-validated over the frames
//! (`MapConfig::cross_validation`); the blind PSF estimate (`srrecon::blind_psf`)
//! alone, the noise estimate (with and without the search for JPEG quantisation) and the CLI's default path, the recommended pipeline with it and with the
//! registration refinement (`srrecon::refine`, which these blurred bursts do not
//! trigger), and that pipeline with the refinement forced, as on a sharp burst.

use criterion::{Criterion, criterion_group, criterion_main};
use imaging::forward::ForwardModel;
use imaging::resample::Psf;
use imaging::scenes::{Scene, render};
use srrecon::blind_psf::{BlindPsfConfig, estimate_blur};
use srrecon::blur_field::BlurFieldConfig;
use srrecon::compression::{Detection, search_block_grid};
use srrecon::map::{CrossValidation, MapConfig};
use srrecon::noise::{NoiseConfig, estimate_noise};
use srrecon::operator::OperatorConfig;
use srrecon::refine::RefineConfig;
use srrecon::{Pipeline, PipelineConfig, ReconstructionConfig, Solver, reconstruct};

fn burst(lr: (usize, usize), scale: f64) -> (Vec<imaging::Image>, Vec<imaging::Transform>) {
    let hr_dim = (
        (lr.0 as f64 * scale).round() as usize,
        (lr.1 as f64 * scale).round() as usize,
    );
    let hr = render(Scene::Buildings, hr_dim, 1).unwrap();
    let fm = ForwardModel {
        frames: 8,
        scale,
        psf: Psf::Gaussian { sigma: 1.0 },
        noise_sigma: 2.0,
        seed: 3,
        ..Default::default()
    };
    let sim = fm.simulate(hr.view()).unwrap();
    (sim.frames, sim.truth.iter().map(|t| t.transform).collect())
}

/// JPEG quality of the compressed frames of the `noise_estimate` group.
const JPEG_QUALITY: u8 = 85;

const CASES: [(&str, (usize, usize), f64); 2] = [
    ("8x128x96_x2.2", (96, 128), 2.2),
    ("8x512x512_x2", (512, 512), 2.0),
];

fn config(scale: f64, solver: Solver) -> ReconstructionConfig {
    ReconstructionConfig {
        operator: OperatorConfig {
            scale,
            psf: Psf::Gaussian { sigma: 1.0 },
            ..Default::default()
        },
        solver,
        ..Default::default()
    }
}

/// `ReconstructionConfig::recommended()` with the benchmark's imaging model.
fn recommended(scale: f64) -> ReconstructionConfig {
    ReconstructionConfig {
        operator: config(scale, Solver::recommended()).operator,
        ..ReconstructionConfig::recommended()
    }
}

fn bench(c: &mut Criterion) {
    for suffix in ["", "_recommended"] {
        let setup = |scale| match suffix {
            "" => config(scale, Solver::default()),
            _ => recommended(scale),
        };
        let mut g = c.benchmark_group(format!("reconstruct_true_transforms{suffix}"));
        g.sample_size(10);
        for (name, lr, scale) in CASES {
            let (frames, transforms) = burst(lr, scale);
            let cfg = setup(scale);
            g.bench_function(name, |b| {
                b.iter(|| reconstruct(&frames, &transforms, 0, &cfg).unwrap())
            });
        }
        g.finish();

        // the full pipeline: local-phase affine registration of frames 1..7, then SR
        let mut g = c.benchmark_group(format!("pipeline_phase_registration{suffix}"));
        g.sample_size(10);
        for (name, lr, scale) in CASES {
            let (frames, _) = burst(lr, scale);
            let cfg = PipelineConfig {
                reconstruction: setup(scale),
                ..Default::default()
            };
            let p = Pipeline::new(cfg);
            g.bench_function(name, |b| b.iter(|| p.run(&frames).unwrap()));
        }
        g.finish();
    }

    // the recommended reconstruction with blur fields estimated per frame
    let mut g = c.benchmark_group("reconstruct_true_transforms_blur_field");
    g.sample_size(10);
    for (name, lr, scale) in CASES {
        let (frames, transforms) = burst(lr, scale);
        let cfg = ReconstructionConfig {
            blur_field: Some(BlurFieldConfig::default()),
            ..recommended(scale)
        };
        g.bench_function(name, |b| {
            b.iter(|| reconstruct(&frames, &transforms, 0, &cfg).unwrap())
        });
    }
    g.finish();

    // the recommended reconstruction with the BTV constant cross-validated over frames
    let mut g = c.benchmark_group("reconstruct_true_transforms_cross_validated");
    g.sample_size(10);
    for (name, lr, scale) in CASES {
        let (frames, transforms) = burst(lr, scale);
        let cfg = ReconstructionConfig {
            solver: Solver::Map(MapConfig {
                cross_validation: Some(CrossValidation::default()),
                ..Default::default()
            }),
            ..recommended(scale)
        };
        g.bench_function(name, |b| {
            b.iter(|| reconstruct(&frames, &transforms, 0, &cfg).unwrap())
        });
    }
    g.finish();

    // the blind PSF estimate alone, and the CLI's default path (recommended pipeline
    // with phase registration and the PSF estimated from the frames)
    let mut g = c.benchmark_group("blind_psf_estimate");
    g.sample_size(10);
    for (name, lr, scale) in CASES {
        let (frames, _) = burst(lr, scale);
        let refs: Vec<_> = frames.iter().collect();
        let cfg = BlindPsfConfig::default();
        g.bench_function(name, |b| {
            b.iter(|| estimate_blur(&refs, scale, None, &cfg).unwrap())
        });
    }
    g.finish();
    // the noise estimate, with the search for JPEG quantisation in the pixels (the
    // default) and without it
    let mut g = c.benchmark_group("noise_estimate");
    for (name, lr, scale) in CASES {
        let (frames, _) = burst(lr, scale);
        let refs: Vec<_> = frames.iter().collect();
        for (variant, detect_jpeg) in [("", Some(Detection::default())), ("_no_jpeg_detection", None)] {
            let cfg = NoiseConfig {
                detect_jpeg,
                ..Default::default()
            };
            g.bench_function(format!("{name}{variant}"), |b| {
                b.iter(|| estimate_noise(&refs, &cfg).unwrap())
            });
        }
        // JPEG frames: the steps found, the kept fractions counted, the noise before
        // compression bounded and the compression error estimated
        let jpegs: Vec<_> = frames
            .iter()
            .map(|f| imaging::noise::jpeg_round_trip(f.view(), JPEG_QUALITY).unwrap())
            .collect();
        let refs: Vec<_> = jpegs.iter().collect();
        let cfg = NoiseConfig::default();
        g.bench_function(format!("{name}_jpeg_frames"), |b| {
            b.iter(|| estimate_noise(&refs, &cfg).unwrap())
        });
        // the same frames cut 3 rows and 5 columns in after decoding: the block grid
        // found first, the steps looked for on it
        let cut: Vec<_> = jpegs
            .iter()
            .map(|f| f.slice(ndarray::s![3.., 5..]).to_owned())
            .collect();
        let refs: Vec<_> = cut.iter().collect();
        g.bench_function(format!("{name}_cropped_jpeg_frames"), |b| {
            b.iter(|| estimate_noise(&refs, &cfg).unwrap())
        });
        // the search for the grid alone, part of every estimate above but the one
        // without detection
        g.bench_function(format!("{name}_block_grid_search"), |b| {
            b.iter(|| search_block_grid(&refs, &Detection::default()))
        });
    }
    g.finish();
    // the CLI's default (refinement only on sharp bursts, which these are not), and
    // with the refinement forced on
    let forced = RefineConfig {
        max_psf_sigma: f64::INFINITY,
        ..Default::default()
    };
    for (group, refine) in [
        (
            "pipeline_phase_registration_recommended_blind_psf",
            RefineConfig::default(),
        ),
        (
            "pipeline_phase_registration_recommended_blind_psf_refined",
            forced,
        ),
    ] {
        let mut g = c.benchmark_group(group);
        g.sample_size(10);
        for (name, lr, scale) in CASES {
            let (frames, _) = burst(lr, scale);
            let p = Pipeline::new(PipelineConfig {
                reconstruction: recommended(scale),
                blind_psf: Some(BlindPsfConfig::default()),
                refine_registration: Some(refine),
                ..Default::default()
            });
            g.bench_function(name, |b| b.iter(|| p.run(&frames).unwrap()));
        }
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
