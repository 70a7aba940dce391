//! The 1-D theory of section 3.6: the phase of a sinusoid through a Gabor filter
//! (eq 3.9 / 3.15), the shift error it implies, and its simulation on a sampled,
//! quantised sinusoid (Fig 3.4).
//!
//! A sinusoid `i(x) = cos(W (x + t))`, `W = omega0 + dw`, through a 1-D Gabor filter of
//! centre `omega0` and width `sigma` (envelope normalised to unit integral, so
//! `G^(v) = exp(-v^2 sigma^2 / 2)`) gives (eq 3.11-3.14)
//!
//! ```text
//! r(x) = 1/2 (A e^{j theta} + B e^{-j theta}),   theta = W (x + t),
//! A = H(W),  B = H(-W),  H(v) = G^(v - omega0) - c G^(v)
//! ```
//!
//! with `c = 0` for the plain filter (then `A = exp(-(dw sigma)^2 / 2)`,
//! `B = exp(-(2 omega0 + dw)^2 sigma^2 / 2)`, exactly eq 3.14) and `c = G^(omega0)` for the
//! zero-mean filter of [`crate::gabor::DcRemoval::Envelope`]. The phase is
//! `phi_t(x) = atan2((A - B) sin theta, (A + B) cos theta)`, which is eq 3.9 / 3.15
//! `atan(tan(theta) (1 - B/A) / (1 + B/A))` on the right branch. The shift estimate from
//! the phase difference at one position is `d = [phi_t(x) - phi_0(x)]_{2pi} / omega0`
//! (the algorithm divides by the filter's frequency; it does not know `dw`), and the error
//! is `|d - t|`. Iterating, the second signal is re-aligned by the estimate and the
//! residual shift measured again: the error falls towards zero (Fig 3.4).
//!
//! The simulation does the same with the sampled kernel of [`crate::gabor::Gabor1d`] on
//! `round(128 cos(W (n + t)))`, `n` integer (the quantisation of Fig 3.4).
//!
//! ```
//! use localphase::theory::ShiftModel;
//! // Fig 3.4 (b): omega0 = 1, sigma = 4, a sinusoid at the filter's own frequency
//! let m = ShiftModel::new(1.0, 4.0, 0.0)?;
//! // B/A = exp(-2 omega0^2 sigma^2) is tiny: the shift is recovered almost exactly
//! assert!((m.shift_estimate(0.0, 0.7) - 0.7).abs() < 1e-6);
//! # Ok::<(), localphase::Error>(())
//! ```

use num_complex::Complex64;

use crate::error::{Error, Result, positive, within_nyquist};
use crate::gabor::{DcRemoval, Gabor1d};

/// The two settings `(omega0 rad/pixel, sigma pixels)` of Fig 3.4 (a) and (b).
pub const FIG_3_4_SETTINGS: [(f64, f64); 2] = [(0.25, 5.0), (1.0, 4.0)];

/// Amplitude scale of the sinusoid before rounding in Fig 3.4.
pub const FIG_3_4_QUANTISATION: f64 = 128.0;

/// A sinusoid at `omega0 + delta_omega` seen through a Gabor filter at `omega0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShiftModel {
    /// Filter centre frequency, rad/pixel, `0 < omega0 <= pi`.
    pub omega0: f64,
    /// Filter envelope width, pixels, `> 0`.
    pub sigma: f64,
    /// Offset of the sinusoid's frequency from the filter's, rad/pixel (`0` = matched;
    /// `+-1 / (sqrt 2 sigma)` = at the cut-off, see [`crate::uncertainty`]).
    pub delta_omega: f64,
    /// DC removal of the filter. [`DcRemoval::None`] is the filter eq 3.9 is derived for.
    pub dc: DcRemoval,
}

/// `wrap` into `(-pi, pi]`.
fn wrap(a: f64) -> f64 {
    use std::f64::consts::PI;
    let w = a - 2.0 * PI * ((a + PI) / (2.0 * PI)).floor();
    if w <= -PI { w + 2.0 * PI } else { w }
}

impl ShiftModel {
    /// The model of the thesis (plain filter, [`DcRemoval::None`]). Errors: `omega0` not
    /// in `(0, pi]`, `sigma <= 0`, the sinusoid's frequency outside `(0, pi]`.
    pub fn new(omega0: f64, sigma: f64, delta_omega: f64) -> Result<Self> {
        let m = Self {
            omega0,
            sigma,
            delta_omega,
            dc: DcRemoval::None,
        };
        m.validate()?;
        Ok(m)
    }

    /// Checks the parameters (see [`ShiftModel::new`]).
    pub fn validate(&self) -> Result<()> {
        positive("omega0", self.omega0)?;
        within_nyquist("omega0", self.omega0)?;
        positive("sigma", self.sigma)?;
        let w = self.signal_omega();
        positive("omega0 + delta_omega", w)?;
        within_nyquist("omega0 + delta_omega", w)?;
        Ok(())
    }

    /// The sinusoid's angular frequency `omega0 + delta_omega`.
    pub fn signal_omega(&self) -> f64 {
        self.omega0 + self.delta_omega
    }

    fn envelope_hat(&self, v: f64) -> f64 {
        (-(v * self.sigma).powi(2) / 2.0).exp()
    }

    /// The filter's (continuous) frequency response `H(v)`.
    pub fn filter_response(&self, v: f64) -> f64 {
        let c = match self.dc {
            DcRemoval::None => 0.0,
            DcRemoval::Envelope => self.envelope_hat(self.omega0),
        };
        self.envelope_hat(v - self.omega0) - c * self.envelope_hat(v)
    }

    /// `(A, B)` of eq 3.14: the responses at the sinusoid's frequency and its mirror.
    pub fn response_coefficients(&self) -> (f64, f64) {
        let w = self.signal_omega();
        (self.filter_response(w), self.filter_response(-w))
    }

    /// The local phase `phi_t(x)` (eq 3.9 / 3.15) at position `x` for shift `t`, in `(-pi, pi]`.
    pub fn phase(&self, x: f64, t: f64) -> f64 {
        let (a, b) = self.response_coefficients();
        let theta = self.signal_omega() * (x + t);
        ((a - b) * theta.sin()).atan2((a + b) * theta.cos())
    }

    /// The shift estimated from the phase difference at `x`: `[phi_t - phi_0]_{2pi} / omega0`.
    pub fn shift_estimate(&self, x: f64, t: f64) -> f64 {
        wrap(self.phase(x, t) - self.phase(x, 0.0)) / self.omega0
    }

    /// The error `|d - t|` of the estimate at `x` for shift `t`.
    pub fn shift_error(&self, x: f64, t: f64) -> f64 {
        (self.shift_estimate(x, t) - t).abs()
    }

    /// Residual shifts `|t_k|` at `x` over `iterations` re-alignments starting from `t0`:
    /// element `k` is the error after `k` updates (`k = 0`: `|t0|`).
    pub fn residuals(&self, x: f64, t0: f64, iterations: usize) -> Vec<f64> {
        let mut t = t0;
        let mut out = Vec::with_capacity(iterations + 1);
        out.push(t.abs());
        for _ in 0..iterations {
            t -= self.shift_estimate(x, t);
            out.push(t.abs());
        }
        out
    }
}

/// Options of the simulation on a sampled sinusoid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimulationOptions {
    /// The sinusoid is scaled by this and rounded to integers; `None` keeps it
    /// unquantised. Default `Some(128)` (Fig 3.4).
    pub quantisation: Option<f64>,
    /// Kernel half-extent in envelope widths (dimensionless). Default 4, so that
    /// truncation stays well below the quantisation noise.
    pub truncate: f64,
}

impl Default for SimulationOptions {
    fn default() -> Self {
        Self {
            quantisation: Some(FIG_3_4_QUANTISATION),
            truncate: 4.0,
        }
    }
}

/// The simulated counterpart of [`ShiftModel`]: the sampled filter on the sampled,
/// quantised sinusoid `q(n, t) = round(scale cos(W (n + t)))` (infinite signal: no border).
#[derive(Debug, Clone)]
pub struct ShiftSimulation {
    model: ShiftModel,
    options: SimulationOptions,
    kernel: Vec<Complex64>,
}

impl ShiftSimulation {
    /// Builds the sampled filter. Errors: invalid model or options.
    pub fn new(model: ShiftModel, options: SimulationOptions) -> Result<Self> {
        model.validate()?;
        if let Some(q) = options.quantisation {
            positive("quantisation", q)?;
        }
        let g = Gabor1d {
            omega: model.omega0,
            sigma: model.sigma,
            phase: 0.0,
            dc: model.dc,
        };
        let kernel = g.kernel(options.truncate)?;
        Ok(Self {
            model,
            options,
            kernel,
        })
    }

    /// The model simulated.
    pub fn model(&self) -> &ShiftModel {
        &self.model
    }

    fn sample(&self, n: f64, t: f64) -> f64 {
        let v = (self.model.signal_omega() * (n + t)).cos();
        match self.options.quantisation {
            Some(q) => (q * v).round(),
            None => v,
        }
    }

    /// The filter response at integer position `x` for shift `t`.
    pub fn response(&self, x: i64, t: f64) -> Complex64 {
        let r = (self.kernel.len() / 2) as i64;
        self.kernel
            .iter()
            .zip(-r..=r)
            .map(|(k, u)| k * self.sample((x - u) as f64, t))
            .sum()
    }

    /// The simulated shift estimate at `x`: `[arg s_t(x) - arg s_0(x)]_{2pi} / omega0`.
    pub fn shift_estimate(&self, x: i64, t: f64) -> f64 {
        let (s0, st) = (self.response(x, 0.0), self.response(x, t));
        (st * s0.conj()).arg() / self.model.omega0
    }

    /// The simulated error `|d - t|` at `x`.
    pub fn shift_error(&self, x: i64, t: f64) -> f64 {
        (self.shift_estimate(x, t) - t).abs()
    }

    /// Simulated residuals over iterations (as [`ShiftModel::residuals`]): at each step
    /// the second sinusoid is re-sampled (and re-quantised) at the residual shift.
    pub fn residuals(&self, x: i64, t0: f64, iterations: usize) -> Vec<f64> {
        let mut t = t0;
        let mut out = Vec::with_capacity(iterations + 1);
        out.push(t.abs());
        for _ in 0..iterations {
            t -= self.shift_estimate(x, t);
            out.push(t.abs());
        }
        out
    }
}

/// Mean errors over positions at one shift.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShiftErrorPoint {
    /// The true shift `t`, pixels.
    pub shift: f64,
    /// Mean over positions of the theoretical error (eq 3.9), pixels.
    pub theory: f64,
    /// Mean over positions of the simulated error, pixels.
    pub simulated: f64,
}

/// Mean residuals over positions after one number of iterations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IterationErrorPoint {
    /// Number of updates done (0 = the initial shift).
    pub iteration: usize,
    /// Mean theoretical residual, pixels.
    pub theory: f64,
    /// Mean simulated residual, pixels.
    pub simulated: f64,
}

/// The integer positions `0..P` over one period `P = ceil(2 pi / W)` of the sinusoid:
/// the error varies with position (Fig 3.4 "at various pixel locations").
pub fn one_period_positions(model: &ShiftModel) -> Vec<i64> {
    let p = (2.0 * std::f64::consts::PI / model.signal_omega()).ceil() as i64;
    (0..p.max(1)).collect()
}

fn check_positions(positions: &[i64]) -> Result<()> {
    if positions.is_empty() {
        return Err(Error::Empty { what: "positions" });
    }
    Ok(())
}

/// Theoretical and simulated mean error over `positions` at each of `shifts` (pixels).
pub fn error_over_shifts(
    sim: &ShiftSimulation,
    shifts: &[f64],
    positions: &[i64],
) -> Result<Vec<ShiftErrorPoint>> {
    check_positions(positions)?;
    crate::error::validate_signal(shifts, "shifts")?;
    let n = positions.len() as f64;
    Ok(shifts
        .iter()
        .map(|&t| ShiftErrorPoint {
            shift: t,
            theory: positions
                .iter()
                .map(|&x| sim.model.shift_error(x as f64, t))
                .sum::<f64>()
                / n,
            simulated: positions.iter().map(|&x| sim.shift_error(x, t)).sum::<f64>() / n,
        })
        .collect())
}

/// Theoretical and simulated mean residual over `positions` after `0..=iterations`
/// re-alignments from the initial shift `t0` (pixels).
pub fn error_over_iterations(
    sim: &ShiftSimulation,
    t0: f64,
    iterations: usize,
    positions: &[i64],
) -> Result<Vec<IterationErrorPoint>> {
    check_positions(positions)?;
    crate::error::validate_signal(&[t0], "t0")?;
    let n = positions.len() as f64;
    let mut theory = vec![0.0; iterations + 1];
    let mut simulated = vec![0.0; iterations + 1];
    for &x in positions {
        for (acc, v) in theory
            .iter_mut()
            .zip(sim.model.residuals(x as f64, t0, iterations))
        {
            *acc += v / n;
        }
        for (acc, v) in simulated.iter_mut().zip(sim.residuals(x, t0, iterations)) {
            *acc += v / n;
        }
    }
    Ok((0..=iterations)
        .map(|k| IterationErrorPoint {
            iteration: k,
            theory: theory[k],
            simulated: simulated[k],
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uncertainty::half_bandwidth_angular;

    /// Continuous convolution by fine quadrature: the independent ground truth of eq 3.14.
    fn numeric_phase(m: &ShiftModel, x: f64, t: f64) -> f64 {
        let (s, w) = (m.sigma, m.signal_omega());
        let c = match m.dc {
            DcRemoval::None => 0.0,
            DcRemoval::Envelope => (-(m.omega0 * s).powi(2) / 2.0).exp(),
        };
        let du = 1e-3;
        let mut acc = Complex64::new(0.0, 0.0);
        let n = (10.0 * s / du) as i64;
        for i in -n..=n {
            let u = i as f64 * du;
            let g = (-(u * u) / (2.0 * s * s)).exp();
            acc += (Complex64::from_polar(1.0, m.omega0 * u) - c) * g * (w * (x - u + t)).cos();
        }
        acc.arg()
    }

    #[test]
    fn closed_form_phase_matches_numeric_convolution_and_eq_3_9() {
        for &(w0, s) in &FIG_3_4_SETTINGS {
            for dw in [0.0, half_bandwidth_angular(s), -half_bandwidth_angular(s)] {
                for dc in [DcRemoval::None, DcRemoval::Envelope] {
                    let m = ShiftModel {
                        omega0: w0,
                        sigma: s,
                        delta_omega: dw,
                        dc,
                    };
                    for &(x, t) in &[(0.0, 0.3), (1.7, -2.0), (5.0, 0.9)] {
                        let (p, q) = (m.phase(x, t), numeric_phase(&m, x, t));
                        assert!(wrap(p - q).abs() < 1e-6, "{m:?} x={x} t={t}: {p} vs {q}");
                    }
                }
                // the literal eq 3.9 (atan of tan) agrees modulo pi
                let m = ShiftModel::new(w0, s, dw).unwrap();
                let kappa = (1.0 - (-2.0 * (w0 * w0 + w0 * dw) * s * s).exp())
                    / (1.0 + (-2.0 * (w0 * w0 + w0 * dw) * s * s).exp());
                for &(x, t) in &[(0.0, 0.3), (2.5, 1.1)] {
                    let lit = ((m.signal_omega() * (t + x)).tan() * kappa).atan();
                    let d = (m.phase(x, t) - lit).rem_euclid(std::f64::consts::PI);
                    assert!(d < 1e-9 || (std::f64::consts::PI - d) < 1e-9);
                }
            }
        }
    }

    #[test]
    fn simulation_matches_theory_within_quantisation_noise() {
        for &(w0, s) in &FIG_3_4_SETTINGS {
            for dw in [0.0, half_bandwidth_angular(s)] {
                let m = ShiftModel::new(w0, s, dw).unwrap();
                let pos = one_period_positions(&m);
                let shifts = [0.2, 0.5, 1.0, 1.5];
                // without quantisation only sampling and truncation separate them: tiny
                let exact = ShiftSimulation::new(
                    m,
                    SimulationOptions {
                        quantisation: None,
                        truncate: 6.0,
                    },
                )
                .unwrap();
                for p in error_over_shifts(&exact, &shifts, &pos).unwrap() {
                    assert!((p.theory - p.simulated).abs() < 1e-5, "{m:?} {p:?}");
                }
                // quantisation to 1/128 of the amplitude: phase noise about 0.5/128 / sqrt(taps)
                // rad per response, so shift noise well under 0.01 / omega0 px
                let q = ShiftSimulation::new(m, SimulationOptions::default()).unwrap();
                for p in error_over_shifts(&q, &shifts, &pos).unwrap() {
                    assert!((p.theory - p.simulated).abs() < 0.005 / w0, "{m:?} {p:?}");
                }
            }
        }
    }

    #[test]
    fn error_is_not_zero_for_an_ideal_filter_at_low_frequency_but_iterations_remove_it() {
        let (w0, s) = FIG_3_4_SETTINGS[0];
        let m = ShiftModel::new(w0, s, 0.0).unwrap();
        let pos = one_period_positions(&m);
        let sim = ShiftSimulation::new(m, SimulationOptions::default()).unwrap();
        let e = error_over_shifts(&sim, &[3.0], &pos).unwrap()[0];
        // "even for ideal band-pass filter the error is not zero at low frequency"
        assert!(e.theory > 0.05, "{e:?}");
        for &(w0, s) in &FIG_3_4_SETTINGS {
            let m = ShiftModel::new(w0, s, half_bandwidth_angular(s)).unwrap();
            let sim = ShiftSimulation::new(m, SimulationOptions::default()).unwrap();
            let t0 = 0.4 * std::f64::consts::PI / m.signal_omega();
            // the residual shrinks by about dw / omega0 per update (0.57 for (a), 0.18 for (b))
            let it = error_over_iterations(&sim, t0, 12, &one_period_positions(&m)).unwrap();
            for w in it.windows(2) {
                assert!(w[1].theory < w[0].theory, "{it:?}");
            }
            assert!(
                it[12].theory < 0.01 * it[0].theory && it[12].simulated < 0.02,
                "{it:?}"
            );
        }
    }

    #[test]
    fn zero_mean_filter_leaks_more_of_the_mirror_frequency() {
        let (w0, s) = (0.5, 2.0);
        let plain = ShiftModel {
            omega0: w0,
            sigma: s,
            delta_omega: 0.0,
            dc: DcRemoval::None,
        };
        let zm = ShiftModel {
            dc: DcRemoval::Envelope,
            ..plain
        };
        let (_, b) = plain.response_coefficients();
        let (_, bz) = zm.response_coefficients();
        assert!((b - (-2.0f64 * (w0 * s).powi(2)).exp()).abs() < 1e-12);
        assert!((bz - (b - (-(w0 * s).powi(2)).exp())).abs() < 1e-12);
        assert!(ShiftModel::new(0.0, 4.0, 0.0).is_err());
        assert!(ShiftModel::new(0.5, -1.0, 0.0).is_err());
        assert!(ShiftModel::new(3.0, 4.0, 0.5).is_err());
    }
}
