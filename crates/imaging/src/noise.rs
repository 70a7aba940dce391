//! Noise and sensor output: seeded additive white Gaussian noise (the term `n_k` of
//! eq 2.32 / 3.1; the thesis's noise sigmas are on the 0..255 scale), 8-bit
//! quantisation, and a JPEG round trip (the compression artefacts of the mobile-phone
//! frames of ch 3.7).

use std::io::Cursor;
use std::path::PathBuf;

use ndarray::{ArrayView2, Axis, Zip};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::image::{Image, validate};

/// The JPEG format's largest side (pixels).
pub const MAX_JPEG_SIDE: usize = 65_535;

/// splitmix64's finaliser: decorrelates the per-row seeds derived from one seed.
pub(crate) fn mix_seed(seed: u64, stream: u64) -> u64 {
    let mut z = seed ^ stream.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Adds white Gaussian noise of standard deviation `sigma` (0..255 scale) to `img`.
/// No clamping (see [`quantize_u8`]). Deterministic for a given `seed`, whatever the
/// number of threads: row `y` draws from its own `StdRng` seeded by a hash of
/// `(seed, y)`. `sigma = 0` returns a copy.
///
/// Errors: empty or non-finite image; `sigma` negative or non-finite.
///
/// ```
/// let img = ndarray::Array2::from_elem((64, 64), 100.0f32);
/// let a = imaging::noise::add_gaussian_noise(img.view(), 3.0, 42).unwrap();
/// let b = imaging::noise::add_gaussian_noise(img.view(), 3.0, 42).unwrap();
/// assert_eq!(a, b);
/// ```
pub fn add_gaussian_noise(img: ArrayView2<'_, f32>, sigma: f64, seed: u64) -> Result<Image> {
    if !sigma.is_finite() || sigma < 0.0 {
        return Err(Error::InvalidParameter {
            name: "sigma",
            value: sigma,
            reason: "must be finite and >= 0",
        });
    }
    validate(img, "image")?;
    let mut out = img.to_owned();
    if sigma == 0.0 {
        return Ok(out);
    }
    let s = sigma as f32;
    out.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(y, mut row)| {
            let mut rng = StdRng::seed_from_u64(mix_seed(seed, y as u64));
            for v in row.iter_mut() {
                let z: f32 = StandardNormal.sample(&mut rng);
                *v += s * z;
            }
        });
    Ok(out)
}

/// Rounds to the nearest integer (halves away from zero) and clamps to `0..=255`, as an
/// 8-bit sensor or file stores the image. NaN becomes 0, `+inf` 255.
///
/// ```
/// let img = ndarray::arr2(&[[-3.2f32, 127.5, 300.0]]);
/// assert_eq!(imaging::noise::quantize_u8(img.view()), ndarray::arr2(&[[0.0f32, 128.0, 255.0]]));
/// ```
pub fn quantize_u8(img: ArrayView2<'_, f32>) -> Image {
    // `as u8` saturates and maps NaN to 0: exactly the clamp wanted
    img.mapv(|v| f32::from(v.round() as u8))
}

fn codec_error(message: String) -> Error {
    Error::Codec {
        path: PathBuf::from("<memory>"),
        message,
    }
}

/// Encodes `img` (quantised to 8 bits, [`quantize_u8`]) as a greyscale JPEG of the
/// given `quality` (1..=100, as in the `image` crate's encoder) in memory and decodes
/// it again: the image a camera or web pipeline would hand over.
///
/// Errors: empty or non-finite image; `quality` outside `1..=100`; a side above
/// [`MAX_JPEG_SIDE`]; a codec failure.
///
/// ```
/// let img = ndarray::Array2::from_shape_fn((32, 32), |(y, x)| (4 * x + 2 * y) as f32);
/// let j = imaging::noise::jpeg_round_trip(img.view(), 90).unwrap();
/// assert_eq!(j.dim(), (32, 32));
/// ```
pub fn jpeg_round_trip(img: ArrayView2<'_, f32>, quality: u8) -> Result<Image> {
    if !(1..=100).contains(&quality) {
        return Err(Error::InvalidParameter {
            name: "quality",
            value: f64::from(quality),
            reason: "JPEG quality must be in 1..=100",
        });
    }
    validate(img, "image")?;
    let (h, w) = img.dim();
    if h > MAX_JPEG_SIDE || w > MAX_JPEG_SIDE {
        return Err(Error::InvalidParameter {
            name: "image side",
            value: h.max(w) as f64,
            reason: "JPEG sides are limited to 65535 pixels",
        });
    }
    let mut bytes = Vec::with_capacity(h * w);
    for row in img.axis_iter(Axis(0)) {
        bytes.extend(row.iter().map(|&v| v.round() as u8));
    }
    let mut encoded = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut encoded, quality)
        .encode(&bytes, w as u32, h as u32, image::ExtendedColorType::L8)
        .map_err(|e| codec_error(format!("JPEG encode: {e}")))?;
    let decoded = image::ImageReader::with_format(Cursor::new(encoded), image::ImageFormat::Jpeg)
        .decode()
        .map_err(|e| codec_error(format!("JPEG decode: {e}")))?
        .into_luma8();
    if (decoded.height() as usize, decoded.width() as usize) != (h, w) {
        return Err(codec_error(format!(
            "JPEG decode returned {}x{}, expected {w}x{h}",
            decoded.width(),
            decoded.height()
        )));
    }
    let mut out = Image::zeros((h, w));
    Zip::indexed(&mut out).for_each(|(y, x), v| {
        *v = f32::from(decoded.get_pixel(x as u32, y as u32).0[0]);
    });
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(h: usize, w: usize) -> Image {
        // edges and texture, so JPEG has something to lose
        Image::from_shape_fn((h, w), |(y, x)| {
            let (xf, yf) = (x as f32, y as f32);
            let bars = if (x / 6) % 2 == 0 { 60.0 } else { 0.0 };
            (90.0 + bars + 40.0 * (0.45 * xf + 0.3 * yf).sin() + 25.0 * (0.9 * yf).cos()).clamp(0.0, 255.0)
        })
    }

    fn rmse(a: &Image, b: &Image) -> f64 {
        (a.iter()
            .zip(b.iter())
            .map(|(p, q)| f64::from(p - q).powi(2))
            .sum::<f64>()
            / a.len() as f64)
            .sqrt()
    }

    #[test]
    fn noise_statistics_match_sigma() {
        let img = Image::from_elem((256, 256), 128.0);
        for &sigma in &[1.0, 3.0, 6.0] {
            let n = add_gaussian_noise(img.view(), sigma, 7).unwrap() - &img;
            let count = n.len() as f64;
            let mean = n.iter().map(|&v| f64::from(v)).sum::<f64>() / count;
            let std = (n.iter().map(|&v| (f64::from(v) - mean).powi(2)).sum::<f64>() / (count - 1.0)).sqrt();
            // standard errors: mean sigma/256 = 0.004 sigma, std sigma/sqrt(2 N) = 0.28 %
            assert!(mean.abs() < 0.02 * sigma, "sigma {sigma}: mean {mean}");
            assert!((std - sigma).abs() < 0.02 * sigma, "sigma {sigma}: std {std}");
            // white: neighbours (along and across rows) are uncorrelated
            let mut cx = 0.0;
            let mut cy = 0.0;
            for y in 0..255 {
                for x in 0..255 {
                    cx += f64::from(n[[y, x]] * n[[y, x + 1]]);
                    cy += f64::from(n[[y, x]] * n[[y + 1, x]]);
                }
            }
            let denom = 255.0 * 255.0 * std * std;
            assert!(
                (cx / denom).abs() < 0.02 && (cy / denom).abs() < 0.02,
                "correlation {} {}",
                cx / denom,
                cy / denom
            );
            // about 95.4 % of the samples within 2 sigma
            let inside = n.iter().filter(|v| f64::from(v.abs()) < 2.0 * sigma).count() as f64 / count;
            assert!((inside - 0.9545).abs() < 0.005, "within 2 sigma: {inside}");
        }
    }

    #[test]
    fn noise_is_seeded() {
        let img = Image::from_elem((16, 16), 50.0);
        let a = add_gaussian_noise(img.view(), 2.0, 1).unwrap();
        let b = add_gaussian_noise(img.view(), 2.0, 1).unwrap();
        let c = add_gaussian_noise(img.view(), 2.0, 2).unwrap();
        assert_eq!(a, b);
        assert!(a.iter().zip(c.iter()).filter(|(p, q)| p != q).count() > 250);
        // rows do not repeat one another
        assert_ne!(a.row(0), a.row(1));
        assert_eq!(add_gaussian_noise(img.view(), 0.0, 3).unwrap(), img);
    }

    #[test]
    fn quantize_rounds_and_clamps() {
        let img = ndarray::arr2(&[[
            -3.2f32,
            -0.4,
            0.49,
            127.4,
            127.5,
            254.6,
            255.4,
            1e9,
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
        ]]);
        let q = quantize_u8(img.view());
        assert_eq!(
            q,
            ndarray::arr2(&[[
                0.0f32, 0.0, 0.0, 127.0, 128.0, 255.0, 255.0, 255.0, 0.0, 255.0, 0.0
            ]])
        );
    }

    #[test]
    fn jpeg_quality_orders_the_error() {
        let img = scene(64, 72);
        let q95 = jpeg_round_trip(img.view(), 95).unwrap();
        let q10 = jpeg_round_trip(img.view(), 10).unwrap();
        let e95 = rmse(&quantize_u8(img.view()), &q95);
        let e10 = rmse(&quantize_u8(img.view()), &q10);
        // quality 95 is visually lossless: about one grey level
        assert!(e95 < 2.0, "q95 rmse {e95}");
        // quality 10 loses clearly more
        assert!(e10 > 3.0 * e95 && e10 > 3.0, "q10 rmse {e10} vs q95 {e95}");
        assert!(q10.iter().all(|v| (0.0..=255.0).contains(v) && v.fract() == 0.0));
        // a flat image survives within one grey level at high quality (DC rounding)
        let flat = Image::from_elem((16, 24), 77.0);
        assert!(
            jpeg_round_trip(flat.view(), 95)
                .unwrap()
                .iter()
                .all(|v| (v - 77.0).abs() <= 1.0)
        );
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let img = scene(8, 8);
        assert!(matches!(
            add_gaussian_noise(img.view(), -1.0, 0),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            add_gaussian_noise(img.view(), f64::NAN, 0),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            jpeg_round_trip(img.view(), 0),
            Err(Error::InvalidParameter { name: "quality", .. })
        ));
        assert!(matches!(
            jpeg_round_trip(img.view(), 101),
            Err(Error::InvalidParameter { .. })
        ));
        let e = Image::zeros((0, 0));
        assert!(matches!(
            add_gaussian_noise(e.view(), 1.0, 0),
            Err(Error::Empty { .. })
        ));
        assert!(matches!(jpeg_round_trip(e.view(), 50), Err(Error::Empty { .. })));
        let mut n = img.clone();
        n[[0, 0]] = f32::NAN;
        assert!(matches!(
            jpeg_round_trip(n.view(), 50),
            Err(Error::NonFinite { .. })
        ));
        assert!(matches!(
            add_gaussian_noise(n.view(), 1.0, 0),
            Err(Error::NonFinite { .. })
        ));
    }
}
