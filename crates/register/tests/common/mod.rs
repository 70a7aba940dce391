//! Synthetic test data: a deterministic multi-octave texture and pairs related by
//! known transforms.
#![allow(dead_code)]

use imaging::geometry::Transform;
use imaging::image::Image;
use imaging::warp::{WarpOptions, warp};

fn hash(mut x: u64) -> f64 {
    x = x.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    x ^= x >> 31;
    x = x.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x ^= x >> 29;
    (x >> 11) as f64 / (1u64 << 53) as f64
}

/// Value noise on a lattice of `cell` pixels, smoothly (cubic) interpolated.
fn value_noise(x: f64, y: f64, cell: f64, seed: u64) -> f64 {
    let (gx, gy) = (x / cell, y / cell);
    let (ix, iy) = (gx.floor() as i64, gy.floor() as i64);
    let (fx, fy) = (gx - ix as f64, gy - iy as f64);
    let s = |t: f64| t * t * (3.0 - 2.0 * t);
    let v = |i: i64, j: i64| {
        hash(seed ^ ((i as u64).wrapping_mul(73_856_093)) ^ ((j as u64).wrapping_mul(19_349_663)))
    };
    let (a, b, c, d) = (v(ix, iy), v(ix + 1, iy), v(ix, iy + 1), v(ix + 1, iy + 1));
    let (sx, sy) = (s(fx), s(fy));
    (a * (1.0 - sx) + b * sx) * (1.0 - sy) + (c * (1.0 - sx) + d * sx) * sy
}

/// A textured test image on 0..255: fractal value noise (cells 32..2 px) plus a few
/// edges, deterministic in `seed`.
pub fn texture(dim: (usize, usize), seed: u64) -> Image {
    Image::from_shape_fn(dim, |(y, x)| {
        let (x, y) = (x as f64, y as f64);
        let mut v = 0.0;
        let mut amp = 1.0;
        let mut cell = 32.0;
        for o in 0..5 {
            v += amp * value_noise(x, y, cell, seed.wrapping_add(o));
            amp *= 0.6;
            cell *= 0.5;
        }
        // a few straight edges (man-made structure)
        let e = if ((x * 0.7 + y * 0.3) / 23.0).floor() as i64 % 2 == 0 {
            0.25
        } else {
            0.0
        };
        (40.0 + 110.0 * v + 80.0 * e) as f32
    })
}

/// The moving image for `truth` (`x_mov = H x_ref`): `moving(H x) = reference(x)`,
/// i.e. `moving = warp(reference, H⁻¹)`. Made from a texture rendered on a larger
/// canvas so that no border is replicated into the moving image.
pub fn pair(dim: (usize, usize), truth: &Transform, seed: u64) -> (Image, Image) {
    let pad = 48;
    let big = texture((dim.0 + 2 * pad, dim.1 + 2 * pad), seed);
    let shift = Transform::translation(pad as f64, pad as f64);
    let opts = WarpOptions::default();
    let reference = warp(big.view(), &shift, dim, &opts).unwrap().image;
    let inv = truth.inverse().unwrap();
    let moving = warp(big.view(), &shift.compose(&inv), dim, &opts).unwrap().image;
    (reference, moving)
}

/// Mean shift error (eq 3.19) over all pixel centres.
pub fn eps_ms(est: &Transform, truth: &Transform, dim: (usize, usize)) -> f64 {
    let mut s = 0.0;
    for y in 0..dim.0 {
        for x in 0..dim.1 {
            let (a, b) = est.apply(x as f64, y as f64).unwrap();
            let (c, d) = truth.apply(x as f64, y as f64).unwrap();
            s += (a - c).hypot(b - d);
        }
    }
    s / (dim.0 * dim.1) as f64
}

/// Adds deterministic Gaussian noise (Box–Muller on the hash) of `sigma`.
pub fn add_noise(img: &Image, sigma: f64, seed: u64) -> Image {
    let mut k = 0u64;
    img.mapv(|v| {
        k += 1;
        let u1 = hash(seed ^ (2 * k)).max(1e-300);
        let u2 = hash(seed ^ (2 * k + 1));
        let n = (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos();
        v + (sigma * n) as f32
    })
}

/// An affine transform about the image centre: rotation `deg`, scale `s`, shear,
/// translation.
pub fn affine_about_centre(dim: (usize, usize), deg: f64, s: f64, shear: f64, tx: f64, ty: f64) -> Transform {
    let (c, sn) = deg.to_radians().sin_cos();
    let (c, sn) = (sn, c);
    let a = Transform::affine(s * c, -s * sn + shear, s * sn, s * c, tx, ty);
    a.about_point((dim.1 as f64 - 1.0) * 0.5, (dim.0 as f64 - 1.0) * 0.5)
}

/// The reference and the moving image cut from one larger scene (real content where
/// the reference does not reach, as in a photograph), `x_mov = truth x_ref`.
pub fn views_of_one_scene(
    scene: imaging::scenes::Scene,
    seed: u64,
    dim: (usize, usize),
    truth: &Transform,
) -> (imaging::Image, imaging::Image) {
    views_of_sizes(scene, seed, dim, dim, truth)
}

/// As [`views_of_one_scene`], with a moving view of `moving_dim` pixels (its top-left
/// pixel where the truth puts it).
pub fn views_of_sizes(
    scene: imaging::scenes::Scene,
    seed: u64,
    dim: (usize, usize),
    moving_dim: (usize, usize),
    truth: &Transform,
) -> (imaging::Image, imaging::Image) {
    use imaging::warp::{WarpOptions, warp};
    let pad = dim.0.max(dim.1).max(moving_dim.0).max(moving_dim.1) / 2;
    let big = imaging::scenes::render(scene, (dim.0 + 2 * pad, dim.1 + 2 * pad), seed).unwrap();
    let crop = Transform::translation(pad as f64, pad as f64);
    let opts = WarpOptions::default();
    let reference = warp(big.view(), &crop, dim, &opts).unwrap().image;
    let moving = warp(
        big.view(),
        &crop.compose(&truth.inverse().unwrap()),
        moving_dim,
        &opts,
    )
    .unwrap()
    .image;
    (reference, moving)
}
