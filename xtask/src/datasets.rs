//! `cargo xtask datasets`: the registration benchmark sets of thesis ch 3.7 from the
//! spec in `datasets/registration.toml`, written to `datasets/generated/registration/`
//! as 8-bit PNG pairs plus a `manifest.json` with the true matrices.
//!
//! Manifest format (paths relative to the manifest):
//!
//! ```text
//! { "convention": "...", "spec": {...}, "pairs": [ { "id", "set", "model",
//!   "reference", "moving", "matrix": [[..],[..],[..]], "scene", "scene_seed",
//!   "degradation": { "noise_sigma", "blur_sigma", "varblur", "illum_darkest",
//!                    "contrast", "jpeg_quality" } }, ... ] }
//! ```

use std::path::Path;

use imaging::Image;
use imaging::geometry::{Model, Transform};
use imaging::scenes::Scene;
use imaging::warp::{WarpOptions, warp};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::sampler::Sampler;

/// Transform ranges of the generated pairs (about the image centre).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TransformRanges {
    /// Rotation up to +- this many degrees.
    pub rotation_deg: f64,
    /// Scale range `[min, max]`.
    pub scale: [f64; 2],
    /// Shear up to +- this.
    pub shear: f64,
    /// Shift up to +- this many pixels in x and y.
    pub shift: f64,
    /// Perspective terms h20, h21 up to +- this (1/px), projective model only.
    pub perspective: f64,
    /// Affine and projective models: the y scale is the x scale times a factor
    /// log-uniform in `[1/aspect, aspect]` (>= 1), instead of drawn from `scale`
    /// independently: a large scale change with a mild anisotropy.
    #[serde(default)]
    pub aspect: Option<f64>,
}

/// One data set of the spec.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SetSpec {
    /// Set name (folder name).
    pub name: String,
    /// Models of the true transforms (`translation`, `similarity`, `affine`, `projective`).
    pub models: Vec<String>,
    /// Pairs per (model, noise level).
    pub pairs: usize,
    /// White-noise sigmas (0..255 scale); one group of pairs per value.
    pub noise: Vec<f64>,
    /// Uniform optical blur sigma in output pixels.
    #[serde(default)]
    pub blur: Option<f64>,
    /// Smoothly varying blur: sigma range `[min, max]` in output pixels, a field per image.
    #[serde(default)]
    pub varblur: Option<[f64; 2]>,
    /// Radial illumination: the darkest gain range `[min, max]` relative to the brightest.
    #[serde(default)]
    pub illum_darkest: Option<[f64; 2]>,
    /// Contrast change of one image of each pair (the reference or the moving image,
    /// at random): `I' = p + c (I - p)` with `c` log-uniform in `[min, max]` and the
    /// pivot `p` uniform in [`CONTRAST_PIVOT`] grey levels, before noise — an
    /// exposure or contrast setting with a black level, or haze.
    #[serde(default)]
    pub contrast: Option<[f64; 2]>,
    /// JPEG quality of a final round trip.
    #[serde(default)]
    pub jpeg: Option<u8>,
    /// Scenes of this set, instead of the spec's.
    #[serde(default)]
    pub scenes: Option<Vec<String>>,
    /// Transform ranges of this set, instead of the spec's.
    #[serde(default)]
    pub transform: Option<TransformRanges>,
    /// The moving image is a crop of its view: each side a fraction in `[min, max]`
    /// of the reference's (drawn per axis), at a random whole-pixel offset that the
    /// true matrix includes — a detail shot against the whole view.
    #[serde(default)]
    pub moving_crop: Option<[f64; 2]>,
}

/// The whole registration spec (`datasets/registration.toml`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RegistrationSpec {
    /// Master seed.
    pub seed: u64,
    /// Output image rows.
    pub rows: usize,
    /// Output image columns.
    pub cols: usize,
    /// Rendering and warping happen at this many times the output resolution.
    pub supersample: usize,
    /// Scene names, lower case (see `imaging::scenes::Scene`).
    pub scenes: Vec<String>,
    /// Transform ranges.
    pub transform: TransformRanges,
    /// The sets.
    #[serde(rename = "set")]
    pub sets: Vec<SetSpec>,
}

/// How one image of a pair was degraded.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Degradation {
    /// White noise sigma (0..255 scale).
    pub noise_sigma: f64,
    /// Uniform optical blur sigma (output pixels).
    pub blur_sigma: Option<f64>,
    /// Varying blur sigma range (output pixels).
    pub varblur: Option<[f64; 2]>,
    /// Darkest illumination gain of the reference and the moving image.
    pub illum_darkest: Option<[f64; 2]>,
    /// Contrast factor of the reference and the moving image (one of them 1).
    #[serde(default)]
    pub contrast: Option<[f64; 2]>,
    /// JPEG quality.
    pub jpeg_quality: Option<u8>,
}

/// One pair of the manifest.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PairRecord {
    /// Unique id.
    pub id: String,
    /// Set name.
    pub set: String,
    /// Model of the true transform.
    pub model: String,
    /// Reference image, relative to the manifest.
    pub reference: String,
    /// Moving image, relative to the manifest.
    pub moving: String,
    /// True matrix, `x_mov = H x_ref`.
    pub matrix: [[f64; 3]; 3],
    /// Source scene.
    pub scene: String,
    /// Seed of the scene.
    pub scene_seed: u64,
    /// Degradation parameters.
    pub degradation: Degradation,
}

/// The manifest file.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Manifest {
    /// The coordinate convention of the matrices.
    pub convention: String,
    /// The spec the sets were made from.
    pub spec: RegistrationSpec,
    /// All pairs.
    pub pairs: Vec<PairRecord>,
}

/// The convention string written into manifests.
pub const CONVENTION: &str = "x_mov = H x_ref; pixel centres at integer coordinates, origin at the centre of the top-left pixel; mov(x) = ref_scene(H^-1 x)";

/// Reads a spec file.
pub fn read_spec(path: &Path) -> Result<RegistrationSpec, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    toml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
}

fn scene_by_name(name: &str) -> Result<Scene, String> {
    Scene::ALL
        .iter()
        .copied()
        .find(|s| s.name().eq_ignore_ascii_case(name))
        .ok_or_else(|| format!("unknown scene '{name}'"))
}

/// Draws a transform of `model` about the centre `(cx, cy)`.
fn sample_transform(
    model: Model,
    r: &TransformRanges,
    cx: f64,
    cy: f64,
    s: &mut Sampler,
) -> Result<Transform, String> {
    let angle = s.symmetric(r.rotation_deg).to_radians();
    let (tx, ty) = (s.symmetric(r.shift), s.symmetric(r.shift));
    let (sin, cos) = angle.sin_cos();
    let m = match model {
        Model::Translation => [[1.0, 0.0, tx], [0.0, 1.0, ty], [0.0, 0.0, 1.0]],
        Model::Similarity => {
            let k = s.uniform(r.scale[0], r.scale[1]);
            [[k * cos, -k * sin, tx], [k * sin, k * cos, ty], [0.0, 0.0, 1.0]]
        }
        Model::Affine | Model::Projective => {
            let sx = s.uniform(r.scale[0], r.scale[1]);
            let sy = match r.aspect {
                Some(a) => sx * s.symmetric(a.ln()).exp(),
                None => s.uniform(r.scale[0], r.scale[1]),
            };
            let sh = s.symmetric(r.shear);
            // R(angle) * diag(sx, sy) * [[1, sh], [0, 1]]
            let a = [
                [cos * sx, cos * sx * sh - sin * sy],
                [sin * sx, sin * sx * sh + cos * sy],
            ];
            let (p, q) = if model == Model::Projective {
                (s.symmetric(r.perspective), s.symmetric(r.perspective))
            } else {
                (0.0, 0.0)
            };
            [[a[0][0], a[0][1], tx], [a[1][0], a[1][1], ty], [p, q, 1.0]]
        }
    };
    let local = Transform::with_model(m, model).map_err(|e| e.to_string())?;
    Ok(local.about_point(cx, cy))
}

/// Renders one image of a pair: the scene seen through `h` (identity for the reference),
/// formed at `ss` times the output resolution, then degraded. `s` draws the per-image
/// random parameters; `contrast` is the image's contrast change `(c, p)`, if any.
#[allow(clippy::too_many_arguments)]
fn form_image(
    scene_hr: &Image,
    margin: usize,
    h: &Transform,
    spec: &RegistrationSpec,
    set: &SetSpec,
    noise: f64,
    contrast: Option<(f64, f64)>,
    s: &mut Sampler,
) -> Result<(Image, Option<f64>), String> {
    let e = |e: imaging::Error| e.to_string();
    let ss = spec.supersample as f64;
    let hr_dim = (spec.rows * spec.supersample, spec.cols * spec.supersample);
    // mov_hr(Y) = scene(H_hr^-1 Y + margin)
    let h_hr = h.rescaled(ss).map_err(e)?;
    let to_scene = Transform::translation(margin as f64, margin as f64).compose(&h_hr.inverse().map_err(e)?);
    let mut img = warp(scene_hr.view(), &to_scene, hr_dim, &WarpOptions::default())
        .map_err(e)?
        .image;
    if let Some(sigma) = set.blur {
        img = imaging::blur::gaussian_blur(img.view(), sigma * ss).map_err(e)?;
    }
    if let Some([lo, hi]) = set.varblur {
        let field = imaging::blur::smooth_field(hr_dim, lo * ss, hi * ss, s.next_u64()).map_err(e)?;
        img = imaging::blur::varying_gaussian_blur(img.view(), field.view()).map_err(e)?;
    }
    let sensor = imaging::resample::Psf::Box { width: ss };
    img = imaging::resample::decimate(img.view(), ss, &sensor).map_err(e)?;
    let mut darkest = None;
    if let Some([lo, hi]) = set.illum_darkest {
        let d = s.uniform(lo, hi);
        // a point source anywhere over the image or a little beyond it
        let cx = s.uniform(-0.25, 1.25) * spec.cols as f64;
        let cy = s.uniform(-0.25, 1.25) * spec.rows as f64;
        let gain = imaging::illumination::radial_falloff(img.dim(), (cx, cy), d).map_err(e)?;
        img = imaging::illumination::apply_gain(img.view(), gain.view()).map_err(e)?;
        darkest = Some(d);
    }
    if let Some((c, p)) = contrast {
        img.mapv_inplace(|v| (p + c * (f64::from(v) - p)) as f32);
    }
    if noise > 0.0 {
        img = imaging::noise::add_gaussian_noise(img.view(), noise, s.next_u64()).map_err(e)?;
    }
    img = imaging::noise::quantize_u8(img.view());
    if let Some(q) = set.jpeg {
        img = imaging::noise::jpeg_round_trip(img.view(), q).map_err(e)?;
    }
    Ok((img, darkest))
}

/// Range of the pivot of a set's contrast change, grey levels: from a black level
/// (darkened image) to a bright haze.
pub const CONTRAST_PIVOT: [f64; 2] = [64.0, 192.0];

/// Extra scene border beyond the exact reach (output pixels): room for the blur and
/// interpolation kernels.
const MARGIN_PAD_PX: usize = 8;

/// How far (output pixels) outside the `rows x cols` view the moving view `H^-1` reaches.
fn view_reach(h: &Transform, rows: usize, cols: usize) -> Result<f64, String> {
    let inv = h.inverse().map_err(|e| e.to_string())?;
    let (w, hh) = ((cols - 1) as f64, (rows - 1) as f64);
    let mut reach: f64 = 0.0;
    for (x, y) in [(0.0, 0.0), (w, 0.0), (0.0, hh), (w, hh)] {
        let (u, v) = inv.apply(x, y).map_err(|e| e.to_string())?;
        reach = reach.max(-u).max(-v).max(u - w).max(v - hh);
    }
    Ok(reach.max(0.0))
}

/// A crop of `img` (the moving view under `h`) with sides a fraction in `[min, max]`
/// of the full ones at a random whole-pixel offset, and the true matrix of the crop.
fn crop_view(
    img: &Image,
    h: &Transform,
    [lo, hi]: [f64; 2],
    s: &mut Sampler,
) -> Result<(Image, Transform), String> {
    if !(lo > 0.0 && lo <= hi && hi <= 1.0) {
        return Err(format!("moving_crop [{lo}, {hi}]: need 0 < min <= max <= 1"));
    }
    let (rows, cols) = img.dim();
    let side = |n: usize, s: &mut Sampler| ((s.uniform(lo, hi) * n as f64).round() as usize).clamp(1, n);
    let (h_rows, h_cols) = (side(rows, s), side(cols, s));
    let (oy, ox) = (s.below(rows - h_rows + 1), s.below(cols - h_cols + 1));
    let crop = img
        .slice(ndarray::s![oy..oy + h_rows, ox..ox + h_cols])
        .to_owned();
    // crop pixel = moving pixel - offset
    let truth = Transform::translation(-(ox as f64), -(oy as f64)).compose(h);
    Ok((crop, truth))
}

/// One pair to make: indices into the spec.
#[derive(Debug, Clone, Copy)]
struct Job {
    set: usize,
    model: usize,
    level: usize,
    index: usize,
}

fn make_pair(spec: &RegistrationSpec, job: Job, out: &Path) -> Result<PairRecord, String> {
    let set = &spec.sets[job.set];
    let model: Model = set.models[job.model].parse()?;
    let noise = set.noise[job.level];
    let mut s = Sampler::new(
        spec.seed,
        &[
            job.set as u64,
            job.model as u64,
            job.level as u64,
            job.index as u64,
        ],
    );
    let scenes = set.scenes.as_ref().unwrap_or(&spec.scenes);
    if scenes.is_empty() {
        return Err(format!("set {}: no scenes", set.name));
    }
    let scene_name = &scenes[s.below(scenes.len())];
    let scene = scene_by_name(scene_name)?;
    let scene_seed = s.next_u64() >> 16;
    let (cx, cy) = ((spec.cols as f64 - 1.0) / 2.0, (spec.rows as f64 - 1.0) / 2.0);
    let ranges = set.transform.as_ref().unwrap_or(&spec.transform);
    let h = sample_transform(model, ranges, cx, cy, &mut s)?;
    // the scene extends beyond the reference view so that the moving view has real
    // content everywhere: render just the extent that H^-1 maps the view onto
    let ss = spec.supersample;
    let margin = ss * (view_reach(&h, spec.rows, spec.cols)?.ceil() as usize + MARGIN_PAD_PX);
    let scene_dim = (spec.rows * ss + 2 * margin, spec.cols * ss + 2 * margin);
    let scene_hr = imaging::scenes::render(scene, scene_dim, scene_seed).map_err(|e| e.to_string())?;
    // the contrast change (c, pivot) and whether the reference (else the moving image)
    // gets it; drawn only for sets that have one, so other sets keep their pairs
    let contrast = set.contrast.map(|[lo, hi]| {
        let c = s.uniform(lo.ln(), hi.ln()).exp();
        let p = s.uniform(CONTRAST_PIVOT[0], CONTRAST_PIVOT[1]);
        ((c, p), s.below(2) == 0)
    });
    let on = |reference: bool| contrast.and_then(|(cp, on_ref)| (on_ref == reference).then_some(cp));
    let (ref_img, d_ref) = form_image(
        &scene_hr,
        margin,
        &Transform::identity(),
        spec,
        set,
        noise,
        on(true),
        &mut s,
    )?;
    let (mov_img, d_mov) = form_image(&scene_hr, margin, &h, spec, set, noise, on(false), &mut s)?;
    // drawn only for sets that crop, so other sets keep their pairs
    let (mov_img, h) = match set.moving_crop {
        Some(range) => crop_view(&mov_img, &h, range, &mut s)?,
        None => (mov_img, h),
    };
    let id = format!("{}-{}-n{}-{:03}", set.name, model.name(), noise, job.index);
    let dir = out.join(&set.name);
    let (rel_ref, rel_mov) = (
        format!("{}/{id}_ref.png", set.name),
        format!("{}/{id}_mov.png", set.name),
    );
    let depth = imaging::io::BitDepth::Eight;
    imaging::io::save_grey(dir.join(format!("{id}_ref.png")), ref_img.view(), depth)
        .map_err(|e| e.to_string())?;
    imaging::io::save_grey(dir.join(format!("{id}_mov.png")), mov_img.view(), depth)
        .map_err(|e| e.to_string())?;
    Ok(PairRecord {
        id,
        set: set.name.clone(),
        model: model.name().into(),
        reference: rel_ref,
        moving: rel_mov,
        matrix: *h.matrix(),
        scene: scene_name.clone(),
        scene_seed,
        degradation: Degradation {
            noise_sigma: noise,
            blur_sigma: set.blur,
            varblur: set.varblur,
            illum_darkest: d_ref.zip(d_mov).map(|(a, b)| [a, b]),
            contrast: contrast.map(|((c, _), on_ref)| if on_ref { [c, 1.0] } else { [1.0, c] }),
            jpeg_quality: set.jpeg,
        },
    })
}

/// Generates every set of `spec` into `out` (created; existing files replaced) and
/// writes `out/manifest.json`. Deterministic: the same spec gives byte-identical files.
pub fn generate_registration(spec: &RegistrationSpec, out: &Path) -> Result<Manifest, String> {
    if spec.rows < 16 || spec.cols < 16 || spec.supersample == 0 || spec.scenes.is_empty() {
        return Err("spec: rows and cols must be >= 16, supersample >= 1, scenes non-empty".into());
    }
    let mut jobs = Vec::new();
    for (si, set) in spec.sets.iter().enumerate() {
        std::fs::create_dir_all(out.join(&set.name)).map_err(|e| format!("{}: {e}", out.display()))?;
        for mi in 0..set.models.len() {
            for li in 0..set.noise.len() {
                for index in 0..set.pairs {
                    jobs.push(Job {
                        set: si,
                        model: mi,
                        level: li,
                        index,
                    });
                }
            }
        }
    }
    let pairs = jobs
        .par_iter()
        .map(|&job| make_pair(spec, job, out))
        .collect::<Result<Vec<_>, _>>()?;
    let manifest = Manifest {
        convention: CONVENTION.into(),
        spec: spec.clone(),
        pairs,
    };
    let json = serde_json::to_string_pretty(&manifest).map_err(|e| e.to_string())?;
    std::fs::write(out.join("manifest.json"), json).map_err(|e| format!("{}: {e}", out.display()))?;
    Ok(manifest)
}

/// Reads a manifest written by [`generate_registration`].
pub fn read_manifest(path: &Path) -> Result<Manifest, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("{}: {e} (run `cargo xtask datasets` first)", path.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny_spec() -> RegistrationSpec {
        let mut spec = read_spec(&crate::workspace_root().join("datasets/registration.toml")).unwrap();
        spec.rows = 40;
        spec.cols = 48;
        for set in &mut spec.sets {
            set.pairs = 1;
            set.noise.truncate(2);
        }
        spec
    }

    fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
        let mut out = Vec::new();
        let mut stack = vec![dir.to_path_buf()];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    stack.push(p);
                } else {
                    let rel = p.strip_prefix(dir).unwrap().to_string_lossy().into_owned();
                    out.push((rel, std::fs::read(&p).unwrap()));
                }
            }
        }
        out.sort();
        out
    }

    #[test]
    fn two_runs_are_byte_identical_and_matrices_are_true() {
        let spec = tiny_spec();
        let base = std::env::temp_dir().join(format!("hqimage-datasets-{}", std::process::id()));
        let (a, b) = (base.join("a"), base.join("b"));
        let m = generate_registration(&spec, &a).unwrap();
        generate_registration(&spec, &b).unwrap();
        let (fa, fb) = (files(&a), files(&b));
        assert_eq!(fa.len(), 2 * m.pairs.len() + 1);
        assert!(fa == fb, "two runs differ");
        // every set is there and every matrix is of its declared model
        for set in ["noise", "varblur", "illum", "combo", "projective", "periodic"] {
            assert!(m.pairs.iter().any(|p| p.set == set), "{set}");
        }
        for p in &m.pairs {
            let model: Model = p.model.parse().unwrap();
            let t = Transform::from_matrix(p.matrix).unwrap();
            assert!(t.model() <= model, "{}", p.id);
        }
        std::fs::remove_dir_all(&base).unwrap();
    }

    #[test]
    fn moving_image_is_the_reference_seen_through_h() {
        // noise-free, blur-free translation pairs, the full moving view and a crop of it:
        // mov(H x) = ref(x) away from the borders
        for moving_crop in [None, Some([0.6, 0.8])] {
            let mut spec = tiny_spec();
            spec.rows = 64;
            spec.cols = 64;
            spec.sets = vec![SetSpec {
                name: "t".into(),
                models: vec!["translation".into()],
                pairs: 1,
                noise: vec![0.0],
                blur: Some(1.0),
                varblur: None,
                illum_darkest: None,
                contrast: None,
                jpeg: None,
                scenes: None,
                transform: None,
                moving_crop,
            }];
            let base = std::env::temp_dir().join(format!("hqimage-datasets-geom-{}", std::process::id()));
            let m = generate_registration(&spec, &base).unwrap();
            let p = &m.pairs[0];
            let r = imaging::io::load_grey(base.join(&p.reference)).unwrap();
            let mv = imaging::io::load_grey(base.join(&p.moving)).unwrap();
            if moving_crop.is_some() {
                let (rows, cols) = mv.dim();
                assert!(
                    (38..=52).contains(&rows) && (38..=52).contains(&cols),
                    "crop {rows}x{cols}"
                );
            }
            let h = Transform::from_matrix(p.matrix).unwrap();
            let opts = WarpOptions {
                mask: true,
                ..WarpOptions::default()
            };
            let back = warp(mv.view(), &h, r.dim(), &opts).unwrap();
            let mask = back.mask.unwrap();
            let (mut err, mut n) = (0.0f64, 0);
            for y in 12..52 {
                for x in 12..52 {
                    // inside the moving view, two pixels clear of its border
                    let (u, v) = h.apply(x as f64, y as f64).unwrap();
                    let clear =
                        u >= 2.0 && v >= 2.0 && u <= mv.dim().1 as f64 - 3.0 && v <= mv.dim().0 as f64 - 3.0;
                    if mask[[y, x]] && clear {
                        err += (back.image[[y, x]] - r[[y, x]]).abs() as f64;
                        n += 1;
                    }
                }
            }
            // 8-bit quantisation and one bicubic resampling: about a grey level on average
            assert!(n > 400, "{n} pixels compared");
            assert!(err / (n as f64) < 2.0, "mean abs diff {}", err / n as f64);
            std::fs::remove_dir_all(&base).unwrap();
        }
    }
}
