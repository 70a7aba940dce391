//! Reading PNG, JPEG, TIFF, BMP and PNM files and writing PNG, JPEG and TIFF, through
//! the `image` crate (and the `tiff` crate for the TIFF sample types `image` lacks).
//!
//! # Loading
//!
//! [`load_grey`] and [`load_color`] accept 8- and 16-bit grey, grey + alpha, RGB and RGBA
//! PNG, JPEG, TIFF, BMP and PNM (PGM, PPM) files, and 32-bit integer or float TIFF.
//! Samples land on the project's 0..255 scale:
//!
//! * 8-bit samples are taken as they are;
//! * 16-bit samples are multiplied by `255 / 65535`, so a 16-bit file keeps its
//!   sub-grey-level precision (`0.0039` grey levels per code);
//! * float samples (nominal range 0..1) are multiplied by 255, unless a sample exceeds
//!   2: such files are on the 0..255 scale already (OpenCV's float copy of an 8-bit
//!   image) and are taken as they are;
//! * 32-bit integer TIFF samples are multiplied by `255 / (2^32 - 1)`.
//!
//! Alpha is dropped (not composited). A colour file read as grey goes through
//! [`crate::image::to_grey`] (BT.601 luma weights); a grey file read as colour has three
//! equal channels.
//!
//! # Saving
//!
//! [`save_grey`] and [`save_color`] choose the format from the file extension
//! (`png`, `jpg`/`jpeg`, `tif`/`tiff`, any case) and write 8- or 16-bit samples
//! ([`BitDepth`]). Each value is clamped to `0..=255`, then rounded to the nearest code:
//! `round(v)` for 8 bits, `round(v * 65535 / 255)` for 16 bits. JPEG stores 8-bit samples
//! only (quality [`JPEG_QUALITY`]); asking for 16-bit JPEG is an error. NaN or infinite
//! pixels are rejected rather than silently clamped.
//!
//! The same conversions are available in memory: [`decode_grey`], [`decode_color`],
//! [`encode_grey`], [`encode_color`].
//!
//! ```
//! use imaging::io::{decode_grey, encode_grey, BitDepth, FileFormat};
//! # fn main() -> imaging::Result<()> {
//! let img = ndarray::Array2::from_shape_fn((8, 8), |(y, x)| (x * 30 + y) as f32 + 0.25);
//! let png = encode_grey(img.view(), FileFormat::Png, BitDepth::Sixteen)?;
//! let back = decode_grey(&png)?;
//! assert!((back[[3, 5]] - img[[3, 5]]).abs() < 0.002);
//! # Ok(())
//! # }
//! ```

use std::io::Cursor;
use std::path::{Path, PathBuf};

use ::image::codecs::jpeg::JpegEncoder;
use ::image::{DynamicImage, ImageBuffer, ImageError, ImageFormat, ImageReader, Luma, Rgb};
use ndarray::{Array3, ArrayView2, ArrayView3, Axis, s};

use crate::error::{Error, Result};
use crate::image::{ColorImage, Image, to_grey, validate};

/// Sample depth of a written file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum BitDepth {
    /// 8 bits per sample (codes 0..=255 = grey levels 0..=255).
    #[default]
    Eight,
    /// 16 bits per sample (codes 0..=65535 = grey levels 0..=255); PNG and TIFF only.
    Sixteen,
}

/// The file formats this module writes (it reads BMP and PNM as well).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FileFormat {
    /// PNG (lossless; 8 or 16 bits).
    Png,
    /// Baseline JPEG (lossy; 8 bits; quality [`JPEG_QUALITY`] when saving).
    Jpeg,
    /// TIFF (lossless, uncompressed; 8 or 16 bits).
    Tiff,
}

impl FileFormat {
    /// The format named by a path's extension: `png`, `jpg`/`jpeg`, `tif`/`tiff`, any
    /// case. Errors ([`Error::Codec`]) on a missing or unknown extension.
    pub fn from_path(path: &Path) -> Result<Self> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("png") => Ok(FileFormat::Png),
            Some("jpg" | "jpeg") => Ok(FileFormat::Jpeg),
            Some("tif" | "tiff") => Ok(FileFormat::Tiff),
            other => Err(Error::Codec {
                path: path.to_path_buf(),
                message: format!(
                    "unsupported file extension {:?} (expected png, jpg, jpeg, tif or tiff)",
                    other.unwrap_or("")
                ),
            }),
        }
    }
}

/// JPEG quality (1..=100) used by [`save_grey`] / [`save_color`]: high enough that a saved
/// benchmark image is close to its source, while still being a real JPEG. Use
/// [`encode_grey_jpeg`] for another quality.
pub const JPEG_QUALITY: u8 = 95;

/// Largest 16-bit code.
const U16_MAX: f32 = 65535.0;
/// Largest 8-bit code = top of the 0..255 scale.
const U8_MAX: f32 = 255.0;
/// Grey levels per 16-bit code.
const U16_SCALE: f32 = U8_MAX / U16_MAX;
/// Largest float sample of a file on the nominal 0..1 scale: files with larger samples
/// are taken to be on the 0..255 scale already (highlights of a 0..1 file may overshoot
/// 1 a little).
const FLOAT_UNIT_MAX: f32 = 2.0;

/// The path reported by errors of the in-memory functions.
fn memory_path() -> PathBuf {
    PathBuf::from("<memory>")
}

fn codec_error(path: &Path, e: ImageError) -> Error {
    match e {
        ImageError::IoError(source) => Error::Io {
            path: path.to_path_buf(),
            source,
        },
        other => Error::Codec {
            path: path.to_path_buf(),
            message: other.to_string(),
        },
    }
}

/// Decodes any supported file into `(rows, cols, channels)` samples on the 0..255 scale.
fn decode_samples(bytes: &[u8], path: &Path) -> Result<Array3<f32>> {
    let reader = ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
    let format = reader.format();
    let dynimg = match reader.decode() {
        Ok(d) => d,
        // `image` reads no grey float TIFF (what OpenCV and most simulators write
        // for float images): the TIFF decoder itself does
        Err(ImageError::Unsupported(_)) if format == Some(ImageFormat::Tiff) => {
            return decode_tiff(bytes, path);
        }
        Err(e) => return Err(codec_error(path, e)),
    };
    let (w, h) = (dynimg.width() as usize, dynimg.height() as usize);
    let (channels, data): (usize, Vec<f32>) = match &dynimg {
        DynamicImage::ImageLuma8(b) => (1, b.as_raw().iter().map(|&v| f32::from(v)).collect()),
        DynamicImage::ImageLumaA8(b) => (2, b.as_raw().iter().map(|&v| f32::from(v)).collect()),
        DynamicImage::ImageRgb8(b) => (3, b.as_raw().iter().map(|&v| f32::from(v)).collect()),
        DynamicImage::ImageRgba8(b) => (4, b.as_raw().iter().map(|&v| f32::from(v)).collect()),
        DynamicImage::ImageLuma16(b) => (1, b.as_raw().iter().map(|&v| f32::from(v) * U16_SCALE).collect()),
        DynamicImage::ImageLumaA16(b) => (2, b.as_raw().iter().map(|&v| f32::from(v) * U16_SCALE).collect()),
        DynamicImage::ImageRgb16(b) => (3, b.as_raw().iter().map(|&v| f32::from(v) * U16_SCALE).collect()),
        DynamicImage::ImageRgba16(b) => (4, b.as_raw().iter().map(|&v| f32::from(v) * U16_SCALE).collect()),
        DynamicImage::ImageRgb32F(b) => (3, float_samples(b.as_raw().clone())),
        // Rgba32F and any future variant: through the library's float conversion.
        other => (4, float_samples(other.to_rgba32f().into_raw())),
    };
    samples_array(h, w, channels, data, path)
}

/// Float samples on the 0..255 scale: nominal 0..1 samples times 255, unless some
/// sample exceeds [`FLOAT_UNIT_MAX`], which says the file is on the 0..255 scale
/// already (as OpenCV writes a float copy of an 8-bit image).
fn float_samples(mut data: Vec<f32>) -> Vec<f32> {
    let max = data.iter().copied().filter(|v| v.is_finite()).fold(0.0, f32::max);
    if max <= FLOAT_UNIT_MAX {
        data.iter_mut().for_each(|v| *v *= U8_MAX);
    }
    data
}

/// Decodes a TIFF the `image` crate does not (grey or grey + alpha float, 32-bit
/// integer samples) with the TIFF decoder directly.
fn decode_tiff(bytes: &[u8], path: &Path) -> Result<Array3<f32>> {
    use ::tiff::ColorType;
    use ::tiff::decoder::{Decoder, DecodingResult};
    let codec = |message: String| Error::Codec {
        path: path.to_path_buf(),
        message,
    };
    let tiff_error = |e: ::tiff::TiffError| codec(e.to_string());
    let mut decoder = Decoder::new(Cursor::new(bytes)).map_err(tiff_error)?;
    let (w, h) = decoder.dimensions().map_err(tiff_error)?;
    let channels = match decoder.colortype().map_err(tiff_error)? {
        ColorType::Gray(_) => 1,
        ColorType::GrayA(_) => 2,
        ColorType::RGB(_) => 3,
        ColorType::RGBA(_) => 4,
        other => return Err(codec(format!("unsupported TIFF colour type {other:?}"))),
    };
    let u32_scale = U8_MAX / u32::MAX as f32;
    let data: Vec<f32> = match decoder.read_image().map_err(tiff_error)? {
        DecodingResult::U8(v) => v.into_iter().map(f32::from).collect(),
        DecodingResult::U16(v) => v.into_iter().map(|v| f32::from(v) * U16_SCALE).collect(),
        DecodingResult::U32(v) => v.into_iter().map(|v| v as f32 * u32_scale).collect(),
        DecodingResult::F32(v) => float_samples(v),
        DecodingResult::F64(v) => float_samples(v.into_iter().map(|v| v as f32).collect()),
        _ => {
            return Err(codec(
                "unsupported TIFF sample format (signed or 16-bit float)".into(),
            ));
        }
    };
    samples_array(h as usize, w as usize, channels, data, path)
}

/// `(rows, cols, channels)` samples from an interleaved buffer.
fn samples_array(h: usize, w: usize, channels: usize, data: Vec<f32>, path: &Path) -> Result<Array3<f32>> {
    if w == 0 || h == 0 {
        return Err(Error::Empty {
            what: "decoded image",
        });
    }
    Array3::from_shape_vec((h, w, channels), data).map_err(|e| Error::Codec {
        path: path.to_path_buf(),
        message: format!("decoded sample buffer has the wrong size: {e}"),
    })
}

/// RGB (3 channels) from decoded samples with 1..=4 channels.
fn samples_to_color(samples: Array3<f32>) -> ColorImage {
    match samples.dim().2 {
        3 => samples,
        c if c >= 3 => samples.slice(s![.., .., 0..3]).to_owned(),
        _ => {
            let grey = samples.index_axis(Axis(2), 0);
            let (h, w) = grey.dim();
            Array3::from_shape_fn((h, w, 3), |(y, x, _)| grey[[y, x]])
        }
    }
}

fn read_file(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Decodes an in-memory PNG/JPEG/TIFF/BMP/PNM (format sniffed from the content) to a grey image
/// on the 0..255 scale (see the [module docs](self) for the conversions).
pub fn decode_grey(bytes: &[u8]) -> Result<Image> {
    let samples = decode_samples(bytes, &memory_path())?;
    to_grey(samples.view())
}

/// Decodes an in-memory PNG/JPEG/TIFF/BMP/PNM to an RGB colour image on the 0..255 scale.
pub fn decode_color(bytes: &[u8]) -> Result<ColorImage> {
    Ok(samples_to_color(decode_samples(bytes, &memory_path())?))
}

/// Loads a PNG, JPEG, TIFF, BMP or PNM file (format sniffed from the content) as a grey image on
/// the 0..255 scale. Colour files are converted with BT.601 luma weights, alpha is
/// dropped, 16-bit samples are scaled by `255 / 65535`.
///
/// Errors: [`Error::Io`] if the file cannot be read, [`Error::Codec`] if it cannot be
/// decoded; both carry the path.
pub fn load_grey(path: impl AsRef<Path>) -> Result<Image> {
    let path = path.as_ref();
    let samples = decode_samples(&read_file(path)?, path)?;
    to_grey(samples.view())
}

/// Loads a PNG, JPEG, TIFF, BMP or PNM file as an RGB colour image `[y, x, channel]` on the 0..255
/// scale. Grey files give three equal channels; alpha is dropped.
///
/// Errors as [`load_grey`].
pub fn load_color(path: impl AsRef<Path>) -> Result<ColorImage> {
    let path = path.as_ref();
    Ok(samples_to_color(decode_samples(&read_file(path)?, path)?))
}

/// The luminance quantisation table of a JPEG file ([`crate::jpeg::luma_quantization`]);
/// `None` for files of other formats and JPEG files without a DCT table.
///
/// Errors: [`Error::Io`] if the file cannot be read.
pub fn load_jpeg_quantization(path: impl AsRef<Path>) -> Result<Option<crate::jpeg::QuantTable>> {
    Ok(crate::jpeg::luma_quantization(&read_file(path.as_ref())?))
}

/// `v` (0..255 scale) as an 8-bit code: clamp to `0..=255`, round to nearest.
#[inline]
pub fn to_u8(v: f32) -> u8 {
    // after the clamp the value is in 0..=255, so the cast is exact
    v.clamp(0.0, U8_MAX).round() as u8
}

/// `v` (0..255 scale) as a 16-bit code: clamp to `0..=255`, scale by `65535 / 255`,
/// round to nearest.
#[inline]
pub fn to_u16(v: f32) -> u16 {
    (v.clamp(0.0, U8_MAX) * (U16_MAX / U8_MAX)).round() as u16
}

fn check_finite_color(img: ArrayView3<'_, f32>) -> Result<()> {
    let (h, w, c) = img.dim();
    if h == 0 || w == 0 || c == 0 {
        return Err(Error::Empty { what: "colour image" });
    }
    for ((y, x, _), v) in img.indexed_iter() {
        if !v.is_finite() {
            return Err(Error::NonFinite {
                what: "colour image",
                x,
                y,
            });
        }
    }
    Ok(())
}

fn dims_u32(rows: usize, cols: usize, path: &Path) -> Result<(u32, u32)> {
    match (u32::try_from(cols), u32::try_from(rows)) {
        (Ok(w), Ok(h)) => Ok((w, h)),
        _ => Err(Error::Codec {
            path: path.to_path_buf(),
            message: format!("image of {rows}x{cols} pixels is too large to encode"),
        }),
    }
}

fn encode_dynamic(dynimg: &DynamicImage, format: FileFormat, quality: u8, path: &Path) -> Result<Vec<u8>> {
    let mut out = Cursor::new(Vec::new());
    let res = match format {
        FileFormat::Png => dynimg.write_to(&mut out, ImageFormat::Png),
        FileFormat::Tiff => dynimg.write_to(&mut out, ImageFormat::Tiff),
        FileFormat::Jpeg => dynimg.write_with_encoder(JpegEncoder::new_with_quality(&mut out, quality)),
    };
    res.map_err(|e| codec_error(path, e))?;
    Ok(out.into_inner())
}

fn jpeg_depth_check(format: FileFormat, depth: BitDepth, path: &Path) -> Result<()> {
    if format == FileFormat::Jpeg && depth == BitDepth::Sixteen {
        return Err(Error::Codec {
            path: path.to_path_buf(),
            message: "JPEG stores 8-bit samples only; use PNG or TIFF for 16 bits".into(),
        });
    }
    Ok(())
}

fn grey_dynamic(img: ArrayView2<'_, f32>, depth: BitDepth, path: &Path) -> Result<DynamicImage> {
    validate(img, "image to encode")?;
    let (rows, cols) = img.dim();
    let (w, h) = dims_u32(rows, cols, path)?;
    let bad_size = || Error::Codec {
        path: path.to_path_buf(),
        message: "sample buffer does not match the image size".into(),
    };
    Ok(match depth {
        BitDepth::Eight => {
            let raw: Vec<u8> = img.iter().map(|&v| to_u8(v)).collect();
            DynamicImage::ImageLuma8(ImageBuffer::<Luma<u8>, _>::from_raw(w, h, raw).ok_or_else(bad_size)?)
        }
        BitDepth::Sixteen => {
            let raw: Vec<u16> = img.iter().map(|&v| to_u16(v)).collect();
            DynamicImage::ImageLuma16(ImageBuffer::<Luma<u16>, _>::from_raw(w, h, raw).ok_or_else(bad_size)?)
        }
    })
}

fn color_dynamic(img: ArrayView3<'_, f32>, depth: BitDepth, path: &Path) -> Result<DynamicImage> {
    check_finite_color(img)?;
    let (rows, cols, c) = img.dim();
    if c != 3 {
        return Err(Error::InvalidParameter {
            name: "channels",
            value: c as f64,
            reason: "a colour image to encode must have 3 (RGB) channels",
        });
    }
    let (w, h) = dims_u32(rows, cols, path)?;
    let bad_size = || Error::Codec {
        path: path.to_path_buf(),
        message: "sample buffer does not match the image size".into(),
    };
    // `iter()` walks [y, x, channel] in logical order = interleaved RGB rows
    Ok(match depth {
        BitDepth::Eight => {
            let raw: Vec<u8> = img.iter().map(|&v| to_u8(v)).collect();
            DynamicImage::ImageRgb8(ImageBuffer::<Rgb<u8>, _>::from_raw(w, h, raw).ok_or_else(bad_size)?)
        }
        BitDepth::Sixteen => {
            let raw: Vec<u16> = img.iter().map(|&v| to_u16(v)).collect();
            DynamicImage::ImageRgb16(ImageBuffer::<Rgb<u16>, _>::from_raw(w, h, raw).ok_or_else(bad_size)?)
        }
    })
}

/// Encodes a grey image (0..255 scale) in memory. Values are clamped to `0..=255` and
/// rounded (see the [module docs](self)); JPEG uses [`JPEG_QUALITY`] and must be 8-bit.
///
/// Errors: empty or non-finite image ([`Error::Empty`], [`Error::NonFinite`]),
/// 16-bit JPEG or an encoder failure ([`Error::Codec`]).
pub fn encode_grey(img: ArrayView2<'_, f32>, format: FileFormat, depth: BitDepth) -> Result<Vec<u8>> {
    let path = memory_path();
    jpeg_depth_check(format, depth, &path)?;
    encode_dynamic(&grey_dynamic(img, depth, &path)?, format, JPEG_QUALITY, &path)
}

/// Encodes a grey image as an 8-bit JPEG of the given `quality` (1..=100; higher is
/// better and larger).
pub fn encode_grey_jpeg(img: ArrayView2<'_, f32>, quality: u8) -> Result<Vec<u8>> {
    if !(1..=100).contains(&quality) {
        return Err(Error::InvalidParameter {
            name: "quality",
            value: f64::from(quality),
            reason: "JPEG quality must be in 1..=100",
        });
    }
    let path = memory_path();
    encode_dynamic(
        &grey_dynamic(img, BitDepth::Eight, &path)?,
        FileFormat::Jpeg,
        quality,
        &path,
    )
}

/// Encodes an RGB colour image `[y, x, channel]` (0..255 scale, 3 channels) in memory,
/// with the conversions of [`encode_grey`].
pub fn encode_color(img: ArrayView3<'_, f32>, format: FileFormat, depth: BitDepth) -> Result<Vec<u8>> {
    let path = memory_path();
    jpeg_depth_check(format, depth, &path)?;
    encode_dynamic(&color_dynamic(img, depth, &path)?, format, JPEG_QUALITY, &path)
}

/// Saves a grey image (0..255 scale) as PNG, JPEG or TIFF, chosen by the extension of
/// `path`, with 8- or 16-bit samples. Values are clamped to `0..=255` and rounded to the
/// nearest code. The file is written in place (callers wanting atomic replacement write
/// to a temporary name and rename).
///
/// Errors: unknown extension or 16-bit JPEG ([`Error::Codec`]), empty or non-finite
/// image, [`Error::Io`] if the file cannot be written.
pub fn save_grey(path: impl AsRef<Path>, img: ArrayView2<'_, f32>, depth: BitDepth) -> Result<()> {
    let path = path.as_ref();
    let format = FileFormat::from_path(path)?;
    jpeg_depth_check(format, depth, path)?;
    let bytes = encode_dynamic(&grey_dynamic(img, depth, path)?, format, JPEG_QUALITY, path)?;
    write_file(path, &bytes)
}

/// Saves an RGB colour image `[y, x, channel]` (0..255 scale, 3 channels) like
/// [`save_grey`].
pub fn save_color(path: impl AsRef<Path>, img: ArrayView3<'_, f32>, depth: BitDepth) -> Result<()> {
    let path = path.as_ref();
    let format = FileFormat::from_path(path)?;
    jpeg_depth_check(format, depth, path)?;
    let bytes = encode_dynamic(&color_dynamic(img, depth, path)?, format, JPEG_QUALITY, path)?;
    write_file(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::LUMA_WEIGHTS;
    use ndarray::Array2;
    use std::sync::atomic::{AtomicUsize, Ordering};

    static COUNTER: AtomicUsize = AtomicUsize::new(0);

    /// A unique file name in the temp directory (process id + counter).
    fn temp_path(stem: &str, ext: &str) -> PathBuf {
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        std::env::temp_dir().join(format!("imaging-io-test-{}-{n}-{stem}.{ext}", std::process::id()))
    }

    /// A ramp with fractional values across the full range.
    fn ramp(rows: usize, cols: usize) -> Image {
        Array2::from_shape_fn((rows, cols), |(y, x)| {
            (x * 255 + y * 97) as f32 / (cols + 3) as f32 % 255.0 + 0.37
        })
    }

    fn max_abs_diff(a: &Image, b: &Image) -> f32 {
        a.iter()
            .zip(b.iter())
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f32::max)
    }

    #[test]
    fn eight_bit_round_trip_png_and_tiff_rounds_to_codes() {
        let img = ramp(20, 33);
        let expected = img.mapv(|v| v.round());
        for ext in ["png", "tif", "TIFF"] {
            let p = temp_path("grey8", ext);
            save_grey(&p, img.view(), BitDepth::Eight).unwrap();
            let back = load_grey(&p).unwrap();
            std::fs::remove_file(&p).unwrap();
            assert_eq!(back.dim(), img.dim());
            assert_eq!(max_abs_diff(&back, &expected), 0.0, "{ext}");
        }
    }

    #[test]
    fn sixteen_bit_round_trip_keeps_sub_grey_level_precision() {
        let img = ramp(17, 29);
        // one 16-bit code is 255/65535 grey levels; rounding errs by at most half of it
        let half_code = 0.5 * 255.0 / 65535.0 + 1e-4;
        for ext in ["png", "tiff"] {
            let p = temp_path("grey16", ext);
            save_grey(&p, img.view(), BitDepth::Sixteen).unwrap();
            let back = load_grey(&p).unwrap();
            std::fs::remove_file(&p).unwrap();
            let err = max_abs_diff(&back, &img);
            assert!(err <= half_code, "{ext}: max error {err}");
            // an 8-bit file could not do better than 0.37 on these values
            assert!(err < 0.01);
        }
    }

    #[test]
    fn clamps_out_of_range_values() {
        let mut img = Image::from_elem((4, 4), 100.0);
        img[[0, 0]] = -20.0;
        img[[1, 1]] = 300.0;
        let back = decode_grey(&encode_grey(img.view(), FileFormat::Png, BitDepth::Eight).unwrap()).unwrap();
        assert_eq!(back[[0, 0]], 0.0);
        assert_eq!(back[[1, 1]], 255.0);
        assert_eq!(back[[2, 2]], 100.0);
    }

    #[test]
    fn colour_round_trip_and_colour_to_grey() {
        let rgb = Array3::from_shape_fn((9, 11, 3), |(y, x, c)| ((x * 20 + y * 7 + c * 60) % 256) as f32);
        for (ext, depth) in [("png", BitDepth::Eight), ("tif", BitDepth::Sixteen)] {
            let p = temp_path("rgb", ext);
            save_color(&p, rgb.view(), depth).unwrap();
            let back = load_color(&p).unwrap();
            assert_eq!(back.dim(), rgb.dim());
            let err = back
                .iter()
                .zip(rgb.iter())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert!(err < 0.01, "{ext}: {err}");
            let grey = load_grey(&p).unwrap();
            std::fs::remove_file(&p).unwrap();
            for ((y, x), g) in grey.indexed_iter() {
                let want: f32 = (0..3).map(|c| LUMA_WEIGHTS[c] * rgb[[y, x, c]]).sum();
                assert!((g - want).abs() < 0.01, "grey at ({x},{y}): {g} vs {want}");
            }
        }
    }

    #[test]
    fn grey_file_loads_as_three_equal_channels() {
        let img = ramp(6, 7);
        let bytes = encode_grey(img.view(), FileFormat::Png, BitDepth::Eight).unwrap();
        let c = decode_color(&bytes).unwrap();
        assert_eq!(c.dim(), (6, 7, 3));
        for ((y, x), v) in img.indexed_iter() {
            for k in 0..3 {
                assert_eq!(c[[y, x, k]], v.round());
            }
        }
    }

    #[test]
    fn jpeg_round_trip_is_close_and_sixteen_bit_jpeg_is_refused() {
        // smooth content: JPEG at quality 95 should stay within a few grey levels
        let img = Array2::from_shape_fn((32, 32), |(y, x)| 60.0 + 3.0 * x as f32 + 1.5 * y as f32);
        let p = temp_path("grey", "jpg");
        save_grey(&p, img.view(), BitDepth::Eight).unwrap();
        let back = load_grey(&p).unwrap();
        std::fs::remove_file(&p).unwrap();
        let rmse = (back
            .iter()
            .zip(img.iter())
            .map(|(a, b)| f64::from(a - b).powi(2))
            .sum::<f64>()
            / img.len() as f64)
            .sqrt();
        assert!(rmse < 2.0, "JPEG rmse {rmse}");
        let p16 = temp_path("grey16", "jpeg");
        assert!(matches!(
            save_grey(&p16, img.view(), BitDepth::Sixteen),
            Err(Error::Codec { .. })
        ));
        assert!(!p16.exists());
        assert!(encode_grey_jpeg(img.view(), 0).is_err());
        assert!(encode_grey_jpeg(img.view(), 40).is_ok());
    }

    #[test]
    fn unknown_extension_is_a_codec_error_with_the_path() {
        let img = ramp(4, 4);
        let p = temp_path("grey", "bmpx");
        match save_grey(&p, img.view(), BitDepth::Eight) {
            Err(Error::Codec { path, .. }) => assert_eq!(path, p),
            other => panic!("expected a codec error, got {other:?}"),
        }
        assert!(!p.exists());
        let no_ext = std::env::temp_dir().join("imaging-io-test-no-extension");
        assert!(matches!(FileFormat::from_path(&no_ext), Err(Error::Codec { .. })));
    }

    #[test]
    fn missing_file_is_an_io_error_with_the_path() {
        let p = temp_path("does-not-exist", "png");
        match load_grey(&p) {
            Err(Error::Io { path, source }) => {
                assert_eq!(path, p);
                assert_eq!(source.kind(), std::io::ErrorKind::NotFound);
            }
            other => panic!("expected an I/O error, got {other:?}"),
        }
        assert!(matches!(load_color(&p), Err(Error::Io { .. })));
    }

    #[test]
    fn garbage_bytes_are_a_codec_error() {
        let p = temp_path("garbage", "png");
        std::fs::write(&p, b"this is not an image at all").unwrap();
        let r = load_grey(&p);
        std::fs::remove_file(&p).unwrap();
        assert!(matches!(r, Err(Error::Codec { .. })), "{r:?}");
    }

    #[test]
    fn bad_images_are_refused() {
        let empty = Image::zeros((0, 5));
        assert!(matches!(
            encode_grey(empty.view(), FileFormat::Png, BitDepth::Eight),
            Err(Error::Empty { .. })
        ));
        let mut nan = Image::zeros((3, 3));
        nan[[2, 1]] = f32::NAN;
        assert!(matches!(
            encode_grey(nan.view(), FileFormat::Tiff, BitDepth::Sixteen),
            Err(Error::NonFinite { x: 1, y: 2, .. })
        ));
        let two_channels = Array3::<f32>::zeros((3, 3, 2));
        assert!(encode_color(two_channels.view(), FileFormat::Png, BitDepth::Eight).is_err());
    }

    /// A grey TIFF of `data` (row-major, `cols` wide) written by the TIFF encoder.
    fn grey_tiff<C>(cols: u32, rows: u32, data: &[C::Inner]) -> Vec<u8>
    where
        C: ::tiff::encoder::colortype::ColorType,
        [C::Inner]: ::tiff::encoder::TiffValue,
    {
        let mut out = Cursor::new(Vec::new());
        let mut enc = ::tiff::encoder::TiffEncoder::new(&mut out).expect("encoder");
        enc.write_image::<C>(cols, rows, data).expect("write");
        out.into_inner()
    }

    #[test]
    fn grey_float_tiff_on_either_scale_lands_on_0_255() {
        let img = ramp(9, 14);
        let unit: Vec<f32> = img.iter().map(|v| v / 255.0).collect();
        let grey = grey_tiff::<::tiff::encoder::colortype::Gray32Float>(14, 9, &unit);
        let back = decode_grey(&grey).expect("0..1 float TIFF");
        assert!(max_abs_diff(&back, &img) < 1e-3, "{}", max_abs_diff(&back, &img));
        // OpenCV writes a float copy of an 8-bit image on the 0..255 scale
        let raw: Vec<f32> = img.iter().copied().collect();
        let back = decode_grey(&grey_tiff::<::tiff::encoder::colortype::Gray32Float>(14, 9, &raw))
            .expect("0..255 float TIFF");
        assert!(max_abs_diff(&back, &img) < 1e-3);
        let wide: Vec<f64> = unit.iter().map(|&v| f64::from(v)).collect();
        let back = decode_color(&grey_tiff::<::tiff::encoder::colortype::Gray64Float>(
            14, 9, &wide,
        ))
        .expect("f64 TIFF");
        assert_eq!(back.dim(), (9, 14, 3));
        assert!((back[[4, 7, 2]] - img[[4, 7]]).abs() < 1e-3);
    }

    #[test]
    fn grey_32_bit_tiff_is_scaled_to_0_255() {
        let codes = [0u32, u32::MAX / 2, u32::MAX, 1 << 24];
        let back =
            decode_grey(&grey_tiff::<::tiff::encoder::colortype::Gray32>(2, 2, &codes)).expect("u32 TIFF");
        for (v, c) in back.iter().zip(codes) {
            assert!(
                (v - c as f32 * 255.0 / u32::MAX as f32).abs() < 1e-3,
                "{v} for code {c}"
            );
        }
    }

    #[test]
    fn bmp_and_pnm_files_are_read() {
        let img = ramp(7, 12).mapv(f32::round);
        let dynimg = grey_dynamic(img.view(), BitDepth::Eight, &memory_path()).expect("grey");
        for format in [ImageFormat::Bmp, ImageFormat::Pnm] {
            let mut out = Cursor::new(Vec::new());
            dynimg.write_to(&mut out, format).expect("encode");
            let back = decode_grey(out.get_ref()).unwrap_or_else(|e| panic!("{format:?}: {e}"));
            // BMP stores grey as RGB, read back through the luma weights
            assert!(max_abs_diff(&back, &img) < 1e-3, "{format:?}");
        }
    }
}
