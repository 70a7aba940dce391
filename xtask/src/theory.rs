//! `cargo xtask theory`: the local-phase shift-error theory of thesis section 3.6 and
//! its simulation, for the two settings of Fig 3.4 (`omega0 = 0.25, sigma = 5` and
//! `omega0 = 1.0, sigma = 4`).
//!
//! For each setting and for a sinusoid at the filter's frequency (`dw = 0`) and at its
//! cut-offs (`dw = +-1 / (sqrt 2 sigma)`), prints the mean (over one period of positions)
//! shift error of eq 3.9 and of the simulation on `round(128 cos(...))`, over a range of
//! shifts and over iterations of re-alignment, and writes the curves to
//! `theory_fig3_4.png` in the output directory (solid: theory, dashed: simulation).

use std::f64::consts::PI;
use std::path::Path;

use localphase::theory::{
    FIG_3_4_SETTINGS, IterationErrorPoint, ShiftErrorPoint, ShiftModel, ShiftSimulation, SimulationOptions,
    error_over_iterations, error_over_shifts, one_period_positions,
};
use localphase::uncertainty::half_bandwidth_angular;
use plotters::prelude::*;

/// Shifts are sampled up to this fraction of the sinusoid's period: beyond half a period
/// the phase difference wraps and the estimate jumps to the neighbouring cycle.
const MAX_SHIFT_FRACTION_OF_PERIOD: f64 = 0.45;
/// Number of shifts in the error-over-shift curves.
const SHIFT_SAMPLES: usize = 46;
/// Initial shift of the iteration curves, as a fraction of the period.
const START_SHIFT_FRACTION_OF_PERIOD: f64 = 0.3;
/// Number of re-alignments shown.
const ITERATIONS: usize = 10;
/// Floor of the logarithmic error axis (pixels): below the simulation's quantisation noise.
const LOG_FLOOR: f64 = 1e-5;
/// Output file name.
const PLOT_FILE: &str = "theory_fig3_4.png";

/// One curve set: a setting and a frequency offset.
struct Curves {
    omega0: f64,
    sigma: f64,
    delta_omega: f64,
    shifts: Vec<ShiftErrorPoint>,
    iterations: Vec<IterationErrorPoint>,
}

fn compute() -> Result<Vec<Curves>, String> {
    let mut out = Vec::new();
    for &(omega0, sigma) in &FIG_3_4_SETTINGS {
        let dwc = half_bandwidth_angular(sigma);
        for delta_omega in [0.0, dwc, -dwc] {
            let model = ShiftModel::new(omega0, sigma, delta_omega).map_err(|e| e.to_string())?;
            let sim = ShiftSimulation::new(model, SimulationOptions::default()).map_err(|e| e.to_string())?;
            let positions = one_period_positions(&model);
            // the shortest period of the set (the sinusoid at the upper cut-off), so that
            // no curve of a setting runs into the phase wrap
            let period = 2.0 * PI / (omega0 + dwc);
            let shifts: Vec<f64> = (1..=SHIFT_SAMPLES)
                .map(|i| i as f64 / SHIFT_SAMPLES as f64 * MAX_SHIFT_FRACTION_OF_PERIOD * period)
                .collect();
            let shifts = error_over_shifts(&sim, &shifts, &positions).map_err(|e| e.to_string())?;
            let t0 = START_SHIFT_FRACTION_OF_PERIOD * period;
            let iterations =
                error_over_iterations(&sim, t0, ITERATIONS, &positions).map_err(|e| e.to_string())?;
            out.push(Curves {
                omega0,
                sigma,
                delta_omega,
                shifts,
                iterations,
            });
        }
    }
    Ok(out)
}

fn print_tables(curves: &[Curves]) {
    println!("Local-phase shift error (thesis Fig 3.4): mean |d - t| over one period of positions, pixels");
    println!(
        "theory = eq 3.9 (continuous), sim = sampled filter on round(128 cos), dw = offset of the sinusoid"
    );
    for set in curves.chunks(3) {
        let Some(first) = set.first() else { continue };
        println!();
        println!(
            "omega0 = {} rad/px, sigma = {} px, cut-off dw = +-{:.4} rad/px",
            first.omega0,
            first.sigma,
            half_bandwidth_angular(first.sigma)
        );
        print!("{:>9}", "shift");
        for c in set {
            print!(" | {:>10} {:>10}", format!("th dw={:+.3}", c.delta_omega), "sim");
        }
        println!();
        let n = first.shifts.len();
        for i in (n / 9..n).step_by((n / 9).max(1)) {
            print!("{:>9.3}", first.shifts[i].shift);
            for c in set {
                print!(" | {:>10.5} {:>10.5}", c.shifts[i].theory, c.shifts[i].simulated);
            }
            println!();
        }
        print!("{:>9}", "iteration");
        for c in set {
            print!(" | {:>10} {:>10}", format!("th dw={:+.3}", c.delta_omega), "sim");
        }
        println!();
        for k in 0..first.iterations.len() {
            print!("{:>9}", k);
            for c in set {
                print!(
                    " | {:>10.5} {:>10.5}",
                    c.iterations[k].theory, c.iterations[k].simulated
                );
            }
            println!();
        }
    }
}

/// Colour of the curves of frequency offset number `i` (0: matched, 1: +cut-off, 2: -cut-off).
fn colour(i: usize) -> RGBColor {
    [
        RGBColor(20, 60, 200),
        RGBColor(200, 40, 30),
        RGBColor(20, 150, 60),
    ][i % 3]
}

fn plot(path: &Path, curves: &[Curves]) -> Result<(), String> {
    // text through the embedded DejaVu font: no system font library needed
    plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular())
        .map_err(|_| "cannot load the embedded DejaVu font".to_string())?;
    let root = BitMapBackend::new(path, (1400, 1000)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let panels = root.split_evenly((2, 2));
    for (col, set) in curves.chunks(3).enumerate() {
        let Some(first) = set.first() else { continue };
        let title = format!(
            "({}) w0 = {}, sigma = {} (solid: eq 3.9, dashed: simulated)",
            ['a', 'b'][col % 2],
            first.omega0,
            first.sigma
        );
        // error over shifts
        let xmax = first.shifts.last().map_or(1.0, |p| p.shift);
        let ymax = set
            .iter()
            .flat_map(|c| c.shifts.iter().map(|p| p.theory.max(p.simulated)))
            .fold(0.0f64, f64::max)
            .max(1e-3)
            * 1.1;
        let mut chart = ChartBuilder::on(&panels[col])
            .caption(format!("{title}: error over shift"), ("sans-serif", 19))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..xmax, 0.0..ymax)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("true shift t (px)")
            .y_desc("mean |d - t| (px)")
            .label_style(("sans-serif", 15))
            .draw()
            .map_err(|e| e.to_string())?;
        for (i, c) in set.iter().enumerate() {
            let style = colour(i).stroke_width(2);
            chart
                .draw_series(LineSeries::new(
                    c.shifts.iter().map(|p| (p.shift, p.theory)),
                    style,
                ))
                .map_err(|e| e.to_string())?
                .label(format!("theory dw = {:+.3}", c.delta_omega))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour(i)));
            chart
                .draw_series(DashedLineSeries::new(
                    c.shifts.iter().map(|p| (p.shift, p.simulated)),
                    6,
                    4,
                    colour(i).into(),
                ))
                .map_err(|e| e.to_string())?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font(("sans-serif", 14))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())?;
        // error over iterations, logarithmic
        let ytop = set
            .iter()
            .filter_map(|c| c.iterations.first().map(|p| p.theory))
            .fold(LOG_FLOOR, f64::max)
            * 2.0;
        let mut chart = ChartBuilder::on(&panels[2 + col])
            .caption(format!("{title}: error over iterations"), ("sans-serif", 19))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..ITERATIONS as f64, (LOG_FLOOR..ytop).log_scale())
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("iteration")
            .y_desc("mean residual shift (px)")
            .label_style(("sans-serif", 15))
            .draw()
            .map_err(|e| e.to_string())?;
        for (i, c) in set.iter().enumerate() {
            let pts = |f: fn(&IterationErrorPoint) -> f64| {
                c.iterations
                    .iter()
                    .map(move |p| (p.iteration as f64, f(p).max(LOG_FLOOR)))
                    .collect::<Vec<_>>()
            };
            chart
                .draw_series(LineSeries::new(pts(|p| p.theory), colour(i).stroke_width(2)))
                .map_err(|e| e.to_string())?
                .label(format!("theory dw = {:+.3}", c.delta_omega))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour(i)));
            chart
                .draw_series(DashedLineSeries::new(
                    pts(|p| p.simulated),
                    6,
                    4,
                    colour(i).into(),
                ))
                .map_err(|e| e.to_string())?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font(("sans-serif", 14))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())?;
    }
    root.present()
        .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    Ok(())
}

/// Prints the Fig 3.4 tables and writes `theory_fig3_4.png` into `out_dir` (created if
/// missing).
pub fn run(out_dir: &Path) -> Result<(), String> {
    std::fs::create_dir_all(out_dir).map_err(|e| format!("cannot create {}: {e}", out_dir.display()))?;
    let curves = compute()?;
    print_tables(&curves);
    let path = out_dir.join(PLOT_FILE);
    plot(&path, &curves)?;
    println!();
    println!("plot: {}", path.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_the_plot_and_errors_fall_over_iterations() {
        let dir = std::env::temp_dir().join(format!("hqimage-theory-{}", std::process::id()));
        run(&dir).unwrap();
        let meta = std::fs::metadata(dir.join(PLOT_FILE)).unwrap();
        assert!(meta.len() > 10_000);
        for c in compute().unwrap() {
            let (first, last) = (c.iterations[0].theory, c.iterations[ITERATIONS].theory);
            assert!(
                last < 0.05 * first,
                "omega0 {} dw {}: {first} -> {last}",
                c.omega0,
                c.delta_omega
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
