//! Properties of local phase against analytic ground truth: sub-pixel shifts (Fig 3.2),
//! blur invariance (section 3.6.2), illumination invariance (3.6.3), confidence (eq 3.5).

use localphase::phase::{self, ConfidenceOptions};
use localphase::{BankOptions, Error, GaborBank, GaborParams, PathChoice};
use ndarray::{Array2, s};
use num_complex::Complex32;

const SIGMA: f64 = 4.0;
/// Kernel radius at the default truncation (3 sigma): the valid region starts here.
const MARGIN: usize = 12;

/// `128 + 50 cos(wx (x + dx) + 0.3) + 40 cos(wy (y + dy) + 1.0)`: `i(x + dx, y + dy)`.
fn two_sinusoids(h: usize, w: usize, wx: f32, wy: f32, dx: f32, dy: f32) -> Array2<f32> {
    Array2::from_shape_fn((h, w), |(y, x)| {
        128.0 + 50.0 * (wx * (x as f32 + dx) + 0.3).cos() + 40.0 * (wy * (y as f32 + dy) + 1.0).cos()
    })
}

fn valid<T: Clone>(a: &Array2<T>) -> ndarray::ArrayView2<'_, T> {
    let (h, w) = a.dim();
    a.slice(s![MARGIN..h - MARGIN, MARGIN..w - MARGIN])
}

#[test]
fn known_subpixel_shift_is_recovered_within_a_hundredth_of_a_pixel() {
    let (wx, wy) = (0.8f32, 0.7f32);
    let (dx, dy) = (0.37f32, -0.23f32);
    let i1 = two_sinusoids(64, 80, wx, wy, 0.0, 0.0);
    let i2 = two_sinusoids(64, 80, wx, wy, dx, dy);
    for path in [PathChoice::Separable, PathChoice::Fft] {
        let bank = GaborBank::new(
            &[
                GaborParams::along_x(wx as f64, SIGMA),
                GaborParams::along_y(wy as f64, SIGMA),
            ],
            BankOptions {
                path,
                ..BankOptions::default()
            },
        )
        .unwrap();
        let (s1, s2) = (bank.filter(i1.view()).unwrap(), bank.filter(i2.view()).unwrap());
        for (k, (omega, truth)) in [(wx, dx), (wy, dy)].into_iter().enumerate() {
            let dphi = phase::phase_difference(s1[k].view(), s2[k].view()).unwrap();
            let d = phase::local_shift(dphi.view(), omega as f64).unwrap();
            let worst = valid(&d).iter().map(|v| (v - truth).abs()).fold(0.0f32, f32::max);
            assert!(worst < 0.01, "{path:?} filter {k}: worst error {worst} px");
        }
    }
}

#[test]
fn one_d_signal_shift_is_recovered() {
    use localphase::Gabor1d;
    let (w, t) = (0.9, 0.61);
    let a: Vec<f64> = (0..200).map(|n| 100.0 + 60.0 * (w * n as f64).cos()).collect();
    let b: Vec<f64> = (0..200)
        .map(|n| 100.0 + 60.0 * (w * (n as f64 + t)).cos())
        .collect();
    let g = Gabor1d {
        omega: w,
        sigma: 4.0,
        ..Gabor1d::default()
    };
    let (sa, sb) = (g.filter(&a, 3.0).unwrap(), g.filter(&b, 3.0).unwrap());
    for i in 20..180 {
        let d = (sb[i] * sa[i].conj()).arg() / w;
        assert!((d - t).abs() < 0.01, "at {i}: {d}");
    }
}

/// Direct convolution along x and y with an even kernel (`k[j]` at offset `j - r`),
/// reflect border; only the interior is compared.
fn blur(img: &Array2<f32>, k: &[f32]) -> Array2<f32> {
    let (h, w) = img.dim();
    let r = (k.len() / 2) as isize;
    let refl = |i: isize, n: usize| -> usize {
        let last = n as isize - 1;
        let p = 2 * last;
        let m = i.rem_euclid(p);
        (if m > last { p - m } else { m }) as usize
    };
    let tmp = Array2::from_shape_fn((h, w), |(y, x)| {
        k.iter()
            .enumerate()
            .map(|(j, v)| v * img[[y, refl(x as isize + j as isize - r, w)]])
            .sum::<f32>()
    });
    Array2::from_shape_fn((h, w), |(y, x)| {
        k.iter()
            .enumerate()
            .map(|(j, v)| v * tmp[[refl(y as isize + j as isize - r, h), x]])
            .sum::<f32>()
    })
}

fn gaussian(sigma: f32) -> Vec<f32> {
    let r = (3.0 * sigma).ceil() as i32;
    let g: Vec<f32> = (-r..=r)
        .map(|j| (-(j * j) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let z: f32 = g.iter().sum();
    g.into_iter().map(|v| v / z).collect()
}

/// `B(w) = sum_j k_j cos(w (j - r))`: the real, even kernel's frequency response.
fn response(k: &[f32], w: f32) -> f32 {
    let r = (k.len() / 2) as f32;
    k.iter()
        .enumerate()
        .map(|(j, v)| v * (w * (j as f32 - r)).cos())
        .sum()
}

#[test]
fn phase_is_blur_invariant_and_amplitude_scales_by_the_blur_response() {
    let w = 0.6f32;
    let img = Array2::from_shape_fn((72, 72), |(_, x)| 128.0 + 60.0 * (w * x as f32 + 0.4).cos());
    let bank = GaborBank::new(&[GaborParams::along_x(w as f64, SIGMA)], BankOptions::default()).unwrap();
    let s0 = bank.filter(img.view()).unwrap().remove(0);
    for kernel in [gaussian(1.0), gaussian(2.0), vec![1.0 / 3.0; 3], vec![0.2; 5]] {
        let blurred = blur(&img, &kernel);
        let sb = bank.filter(blurred.view()).unwrap().remove(0);
        let b = response(&kernel, w);
        // compare where neither the blur nor the filter reaches the border
        let m = MARGIN + kernel.len() / 2;
        for y in m..72 - m {
            for x in m..72 - m {
                let (a, c) = (s0[[y, x]], sb[[y, x]]);
                let dphi = phase::arg(c * a.conj());
                // a box of width 5 at 0.6 rad/px has B < 0: the phase flips by pi
                let expect = if b < 0.0 { std::f32::consts::PI } else { 0.0 };
                assert!(
                    phase::wrap_phase(dphi - expect).abs() < 1e-3,
                    "phase moved by {dphi}"
                );
                assert!(
                    (c.norm() / a.norm() - b.abs()).abs() < 1e-3 * b.abs().max(0.05),
                    "amplitude {} vs {b}",
                    c.norm() / a.norm()
                );
            }
        }
    }
}

#[test]
fn phase_is_invariant_to_gain_and_offset() {
    let img = two_sinusoids(64, 64, 0.9, 0.5, 0.0, 0.0);
    let bank = GaborBank::new(
        &[
            GaborParams::along_x(0.9, SIGMA),
            GaborParams::along_y(0.5, SIGMA),
            GaborParams::oriented(0.7, 0.8, 4.0, 4.0),
        ],
        BankOptions::default(),
    )
    .unwrap();
    let base = bank.filter(img.view()).unwrap();
    for gain in [0.3f32, 0.75, 1.7, 3.0] {
        for offset in [0.0f32, 40.0] {
            let lit = img.map(|v| gain * v + offset);
            let out = bank.filter(lit.view()).unwrap();
            for (a, b) in base.iter().zip(&out) {
                for (p, q) in valid(a).iter().zip(valid(b).iter()) {
                    if p.norm() < 1.0 {
                        continue;
                    }
                    // zero-mean filters: the offset vanishes, the gain scales the amplitude
                    assert!(phase::arg(q * p.conj()).abs() < 1e-3);
                    assert!((q.norm() / p.norm() - gain).abs() < 1e-3 * gain);
                }
            }
        }
    }
}

#[test]
fn confidence_is_one_for_identical_falls_with_mismatch_and_zero_when_flat() {
    // left half textured, right half flat
    let img = Array2::from_shape_fn((48, 96), |(y, x)| {
        if x < 48 {
            128.0 + 50.0 * (0.8 * x as f32).cos() + 20.0 * (0.6 * y as f32).sin()
        } else {
            90.0
        }
    });
    let bank = GaborBank::new(&[GaborParams::along_x(0.8, SIGMA)], BankOptions::default()).unwrap();
    let s = bank.filter(img.view()).unwrap().remove(0);
    let e = phase::local_energy(img.view(), SIGMA).unwrap();
    let opts = ConfidenceOptions::default();
    let same = phase::confidence(s.view(), s.view(), e.view(), e.view(), &opts).unwrap();
    for y in MARGIN..48 - MARGIN {
        for x in MARGIN..48 - MARGIN {
            assert_eq!(same[[y, x]], 1.0);
        }
        for x in 48 + MARGIN + 1..96 {
            assert_eq!(same[[y, x]], 0.0, "flat region at x = {x}");
        }
    }
    for ratio in [0.9f32, 0.5, 0.2] {
        let weaker = s.map(|z| z * ratio);
        let c = phase::confidence(s.view(), weaker.view(), e.view(), e.view(), &opts).unwrap();
        let v = c[[24, 24]];
        assert!((v - ratio).abs() < 1e-5, "{ratio}: {v}");
    }
    // amplitude below the relative threshold: zero
    let faint = s.map(|z| z * 0.01);
    let c = phase::confidence(s.view(), faint.view(), e.view(), e.view(), &opts).unwrap();
    assert_eq!(c[[24, 24]], 0.0);
    // the combined call gives the same confidence and the shift of identical inputs is 0
    let (d, c2) =
        phase::local_shift_with_confidence(s.view(), s.view(), e.view(), e.view(), 0.8, &opts).unwrap();
    assert_eq!(c2, same);
    assert!(d.iter().all(|v| v.abs() < 1e-6));
}

#[test]
fn confidence_rejects_white_noise_mostly() {
    // deterministic pseudo-noise: the filter passes a small share of its energy
    let mut state = 12345u64;
    let img = Array2::from_shape_fn((96, 96), |_| {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        128.0 + ((state >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 40.0
    });
    let bank = GaborBank::new(&[GaborParams::along_x(0.8, SIGMA)], BankOptions::default()).unwrap();
    let s = bank.filter(img.view()).unwrap().remove(0);
    let e = phase::local_energy(img.view(), SIGMA).unwrap();
    let c = phase::confidence(
        s.view(),
        s.view(),
        e.view(),
        e.view(),
        &ConfidenceOptions::default(),
    )
    .unwrap();
    let kept = valid(&c).iter().filter(|&&v| v > 0.0).count() as f64 / valid(&c).len() as f64;
    // Rayleigh amplitude with rms 0.07 E: P(|s| > 0.1 E) = exp(-(0.1/0.0705)^2) = 0.13
    assert!(kept < 0.3, "kept {kept}");
}

#[test]
fn phase_functions_reject_bad_input() {
    let a = Array2::<Complex32>::zeros((4, 4));
    let b = Array2::<Complex32>::zeros((4, 5));
    assert!(matches!(
        phase::phase_difference(a.view(), b.view()),
        Err(Error::SizeMismatch { .. })
    ));
    let d = Array2::<f32>::zeros((4, 4));
    assert!(phase::local_shift(d.view(), 0.0).is_err());
    assert!(matches!(
        phase::local_shift(d.view(), 3.5),
        Err(Error::AboveNyquist { .. })
    ));
    assert!(phase::local_energy(Array2::<f32>::zeros((0, 0)).view(), 2.0).is_err());
    assert!(phase::local_energy(d.view(), 0.0).is_err());
    let bad = ConfidenceOptions {
        relative_threshold: f32::NAN,
        ..ConfidenceOptions::default()
    };
    assert!(phase::confidence(a.view(), a.view(), d.view(), d.view(), &bad).is_err());
    let e5 = Array2::<f32>::zeros((4, 5));
    assert!(
        phase::confidence(
            a.view(),
            a.view(),
            d.view(),
            e5.view(),
            &ConfidenceOptions::default()
        )
        .is_err()
    );
}
