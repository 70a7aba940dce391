//! The luminance quantisation table of a JPEG file: what the encoder threw away.
//!
//! A JPEG encoder transforms each 8 x 8 block of the luminance by the orthonormal
//! DCT-II and rounds coefficient `(v, u)` to a multiple of the step `q_vu` of its
//! quantisation table; the table is stored in the file (DQT segment) and assigned to
//! the luminance component in the frame header (SOF). Knowing it, the error the
//! compression added can be estimated from the decoded pixels
//! (`srrecon::noise` does, for the regularisation of super-resolution): the
//! high-pass noise estimators cannot see it, because the quantiser has removed the
//! high frequencies they look at.
//!
//! Only the markers are parsed (no entropy decoding). Baseline, extended and
//! progressive DCT files (SOF0-2, SOF9-10) have a table; lossless files and data that
//! is not a well-formed JPEG header give `None`.
//!
//! ```
//! use ndarray::Array2;
//! // the `image` crate's encoder at quality 100 quantises every coefficient by 1
//! let img = Array2::from_shape_fn((16, 16), |(y, x)| ((x * y) % 251) as u8);
//! let mut bytes = Vec::new();
//! image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, 100)
//!     .encode(img.as_slice().unwrap(), 16, 16, image::ExtendedColorType::L8)
//!     .unwrap();
//! let table = imaging::jpeg::luma_quantization(&bytes).unwrap();
//! assert!(table.steps().iter().all(|&q| q == 1));
//! ```

/// Natural (row-major) index of the `k`-th coefficient in the zig-zag order in which
/// DQT segments store the steps.
const ZIGZAG: [usize; 64] = [
    0, 1, 8, 16, 9, 2, 3, 10, 17, 24, 32, 25, 18, 11, 4, 5, 12, 19, 26, 33, 40, 48, 41, 34, 27, 20, 13, 6, 7,
    14, 21, 28, 35, 42, 49, 56, 57, 50, 43, 36, 29, 22, 15, 23, 30, 37, 44, 51, 58, 59, 52, 45, 38, 31, 39,
    46, 53, 60, 61, 54, 47, 55, 62, 63,
];
/// Start of image.
const SOI: u8 = 0xD8;
/// Define quantisation table(s).
const DQT: u8 = 0xDB;
/// Start of scan: the entropy-coded data follows, the header is over.
const SOS: u8 = 0xDA;
/// End of image.
const EOI: u8 = 0xD9;
/// Frame headers of DCT-based processes (baseline, extended, progressive; Huffman
/// and arithmetic coding): the ones with quantisation tables.
const DCT_FRAMES: [u8; 5] = [0xC0, 0xC1, 0xC2, 0xC9, 0xCA];
/// Frame headers of the other processes (lossless, hierarchical): no usable table.
const OTHER_FRAMES: [u8; 8] = [0xC3, 0xC5, 0xC6, 0xC7, 0xCB, 0xCD, 0xCE, 0xCF];
/// Block side of the JPEG DCT.
pub const BLOCK: usize = 8;
/// The example luminance table of the JPEG standard (ITU T.81 Annex K.1), natural
/// order: libjpeg and the encoders derived from it (OpenCV, Pillow, image-rs, most
/// browsers) scale it by the quality setting.
pub const ANNEX_K_LUMA: [u16; 64] = [
    16, 11, 10, 16, 24, 40, 51, 61, 12, 12, 14, 19, 26, 58, 60, 55, 14, 13, 16, 24, 40, 57, 69, 56, 14, 17,
    22, 29, 51, 87, 80, 62, 18, 22, 37, 56, 68, 109, 103, 77, 24, 35, 55, 64, 81, 104, 113, 92, 49, 64, 78,
    87, 103, 121, 120, 101, 72, 92, 95, 98, 112, 100, 103, 99,
];

/// A quantisation table in natural order: [`QuantTable::step`]`(v, u)` is the step of
/// the DCT coefficient of vertical frequency `v` and horizontal frequency `u` (0..8),
/// on the 0..255 scale of 8-bit samples (DCT normalised as in the JPEG standard,
/// where the orthonormal 2-D transform of the block minus 128 is meant).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QuantTable {
    steps: [u16; 64],
}

impl QuantTable {
    /// A table from its 64 steps in natural (row-major) order; `None` if a step is 0.
    pub fn new(steps: [u16; 64]) -> Option<Self> {
        steps.iter().all(|&q| q > 0).then_some(Self { steps })
    }

    /// A table from 64 steps in natural order, a step of 0 taken as 1.
    pub fn clamped(steps: [u16; 64]) -> Self {
        Self {
            steps: steps.map(|q| q.max(1)),
        }
    }

    /// The 64 steps in natural (row-major) order.
    pub fn steps(&self) -> &[u16; 64] {
        &self.steps
    }

    /// Step of the coefficient of vertical frequency `v`, horizontal `u` (each taken
    /// modulo 8).
    pub fn step(&self, v: usize, u: usize) -> u16 {
        self.steps[(v % BLOCK) * BLOCK + u % BLOCK]
    }

    /// Mean of the squared steps: the larger, the coarser the quantisation.
    pub fn mean_square_step(&self) -> f64 {
        self.steps.iter().map(|&q| f64::from(q).powi(2)).sum::<f64>() / 64.0
    }
}

/// Big-endian u16 at `at`, if the data reach that far.
fn be16(bytes: &[u8], at: usize) -> Option<usize> {
    let hi = *bytes.get(at)?;
    let lo = *bytes.get(at + 1)?;
    Some(usize::from(hi) << 8 | usize::from(lo))
}

/// The tables of one DQT segment's payload, as (destination, table).
fn parse_dqt(payload: &[u8], tables: &mut [Option<QuantTable>; 4]) -> Option<()> {
    let mut at = 0;
    while at < payload.len() {
        let spec = *payload.get(at)?;
        let (precision, destination) = (spec >> 4, usize::from(spec & 0x0F));
        at += 1;
        let width = match precision {
            0 => 1,
            1 => 2,
            _ => return None,
        };
        let mut steps = [0u16; 64];
        for &natural in &ZIGZAG {
            let q = if width == 1 {
                u16::from(*payload.get(at)?)
            } else {
                u16::try_from(be16(payload, at)?).ok()?
            };
            steps[natural] = q;
            at += width;
        }
        *tables.get_mut(destination)? = Some(QuantTable::new(steps)?);
    }
    Some(())
}

/// The quantisation table of the first component (the luminance of a YCbCr or
/// greyscale JPEG) of `bytes`, or `None` when they are not a DCT-based JPEG with a
/// well-formed header (module docs).
pub fn luma_quantization(bytes: &[u8]) -> Option<QuantTable> {
    if bytes.get(..2)? != [0xFF, SOI] {
        return None;
    }
    let mut tables: [Option<QuantTable>; 4] = [None; 4];
    let mut luma_destination = None;
    let mut at = 2;
    loop {
        if *bytes.get(at)? != 0xFF {
            return None;
        }
        // fill bytes: any number of 0xFF before a marker
        while *bytes.get(at + 1)? == 0xFF {
            at += 1;
        }
        let marker = *bytes.get(at + 1)?;
        at += 2;
        // markers without a length: TEM and RST0-7
        if marker == 0x01 || (0xD0..=0xD7).contains(&marker) {
            continue;
        }
        if marker == SOS || marker == EOI {
            break;
        }
        let length = be16(bytes, at)?;
        let payload = bytes.get(at + 2..at + length.checked_sub(2)? + 2)?;
        if marker == DQT {
            parse_dqt(payload, &mut tables)?;
        } else if DCT_FRAMES.contains(&marker) {
            // P, Y, X, Nf, then per component: id, sampling, table destination
            luma_destination = Some(usize::from(*payload.get(8)?));
        } else if OTHER_FRAMES.contains(&marker) {
            return None;
        }
        at += length;
    }
    // a DQT may legally follow the frame header, so the lookup waits for the scan
    *tables.get(luma_destination?)?
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A minimal header: SOI, an APP0 to skip, a DQT (8-bit, destination `dest`) with
    /// `table` in zig-zag order, a greyscale SOF0 using destination `dest`, SOS.
    fn header(table: &[u16; 64], dest: u8, precision16: bool) -> Vec<u8> {
        let mut b = vec![0xFF, SOI, 0xFF, 0xE0, 0x00, 0x04, 0xAB, 0xCD];
        let width = if precision16 { 2 } else { 1 };
        let len = 2 + 1 + 64 * width;
        b.extend([
            0xFF,
            DQT,
            (len >> 8) as u8,
            len as u8,
            (u8::from(precision16) << 4) | dest,
        ]);
        for &natural in &ZIGZAG {
            let q = table[natural];
            if precision16 {
                b.extend(q.to_be_bytes());
            } else {
                b.push(q as u8);
            }
        }
        b.extend([
            0xFF, 0xC0, 0x00, 0x0B, 8, 0x00, 0x10, 0x00, 0x10, 1, 1, 0x11, dest,
        ]);
        b.extend([0xFF, SOS, 0x00, 0x08, 1, 1, 0x00, 0x00, 0x3F, 0x00]);
        b
    }

    #[test]
    fn a_hand_written_header_gives_its_table_in_natural_order() {
        for (dest, wide) in [(0u8, false), (2, false), (1, true)] {
            let t = luma_quantization(&header(&ANNEX_K_LUMA, dest, wide)).unwrap();
            assert_eq!(t.steps(), &ANNEX_K_LUMA);
            assert_eq!(t.step(0, 1), 11);
            assert_eq!(t.step(1, 0), 12);
            assert_eq!(t.step(7, 7), 99);
        }
    }

    #[test]
    fn encoded_files_carry_the_quality_scaled_standard_table() {
        // the image crate scales Annex K by the IJG rule: 5000 / Q below 50, 200 - 2Q above
        let img: Vec<u8> = (0..32 * 32).map(|i| ((i * 37) % 256) as u8).collect();
        for quality in [30u8, 75, 90] {
            let mut bytes = Vec::new();
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality)
                .encode(&img, 32, 32, image::ExtendedColorType::L8)
                .unwrap();
            let t = luma_quantization(&bytes).unwrap();
            let scale = if quality < 50 {
                5000 / u32::from(quality)
            } else {
                200 - 2 * u32::from(quality)
            };
            for (k, &q) in t.steps().iter().enumerate() {
                let want = ((u32::from(ANNEX_K_LUMA[k]) * scale + 50) / 100).clamp(1, 255);
                assert!(
                    u32::from(q).abs_diff(want) <= 1,
                    "q {quality} k {k}: {q} vs {want}"
                );
            }
        }
    }

    #[test]
    fn other_data_gives_none() {
        assert_eq!(luma_quantization(&[]), None);
        assert_eq!(luma_quantization(b"\x89PNG\r\n\x1a\n"), None);
        let good = header(&ANNEX_K_LUMA, 0, false);
        // truncated anywhere before the scan
        for cut in [3, 10, 40, good.len() - 12] {
            assert_eq!(luma_quantization(&good[..cut]), None, "cut at {cut}");
        }
        // a zero step, and a frame header naming a table that was never defined
        let mut zero = ANNEX_K_LUMA;
        zero[5] = 0;
        assert_eq!(luma_quantization(&header(&zero, 0, false)), None);
        let mut missing = good.clone();
        let sof = missing.len() - 11;
        missing[sof] = 3;
        assert_eq!(luma_quantization(&missing), None);
        // a lossless frame
        let mut lossless = good;
        let sof_marker = lossless.len() - 22;
        assert_eq!(lossless[sof_marker], 0xC0);
        lossless[sof_marker] = 0xC3;
        assert_eq!(luma_quantization(&lossless), None);
    }
}
