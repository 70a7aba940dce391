//! The registration tables of thesis ch 3.7 (`cargo xtask tables`): every method on
//! every pair of `datasets/generated/registration/`, scored by the mean shift error
//! `eps_ms` (eq 3.19) against the true matrix, printed beside the thesis's figures and
//! written to `docs/results/registration.md`.
//!
//! A run that returns `Err` (non-convergence, too little texture) is a *failure*; a
//! run reported as converged with `eps_ms > 1 px` is a *silent wrong answer*, the worst
//! outcome, counted separately.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use imaging::geometry::{Model, Transform};
use register::{Config, Method};

use crate::bounds::Figure;
use crate::datasets::{Manifest, PairRecord, read_manifest};

/// `eps_ms` above which a converged result counts as a silent wrong answer (px).
const WRONG_ANSWER_PX: f64 = 1.0;

/// Methods compared per (set, model), as in the thesis's tables.
fn methods_for(set: &str, model: Model) -> Vec<Method> {
    match (set, model) {
        (_, Model::Similarity) => vec![Method::Phase, Method::Fmt, Method::Gd],
        (_, Model::Translation) => vec![Method::Phase, Method::PhaseCorr, Method::Gd],
        _ => vec![Method::Phase, Method::Gd, Method::Ransac],
    }
}

/// One registration of one pair.
#[derive(Debug, Clone)]
struct Outcome {
    pair: usize,
    method: Method,
    eps: Option<f64>,
    wrong: bool,
    ms: f64,
}

/// Summary of a group of outcomes.
#[derive(Debug, Clone, Default)]
struct Stats {
    median: f64,
    mean: f64,
    n: usize,
    failures: usize,
    wrong: usize,
    ms: f64,
}

fn stats(outs: &[&Outcome]) -> Stats {
    let mut e: Vec<f64> = outs.iter().filter_map(|o| o.eps).collect();
    e.sort_by(f64::total_cmp);
    let median = if e.is_empty() {
        f64::NAN
    } else if e.len() % 2 == 1 {
        e[e.len() / 2]
    } else {
        0.5 * (e[e.len() / 2 - 1] + e[e.len() / 2])
    };
    let mean = if e.is_empty() {
        f64::NAN
    } else {
        e.iter().sum::<f64>() / e.len() as f64
    };
    let mut ms: Vec<f64> = outs.iter().map(|o| o.ms).collect();
    ms.sort_by(f64::total_cmp);
    Stats {
        median,
        mean,
        n: outs.len(),
        failures: outs.iter().filter(|o| o.eps.is_none()).count(),
        wrong: outs.iter().filter(|o| o.wrong).count(),
        ms: ms.get(ms.len() / 2).copied().unwrap_or(f64::NAN),
    }
}

fn load_pair(root: &Path, p: &PairRecord) -> Result<(imaging::Image, imaging::Image, Transform), String> {
    let r = imaging::io::load_grey(root.join(&p.reference)).map_err(|e| e.to_string())?;
    let m = imaging::io::load_grey(root.join(&p.moving)).map_err(|e| e.to_string())?;
    let h = Transform::from_matrix(p.matrix).map_err(|e| e.to_string())?;
    Ok((r, m, h))
}

fn run_one(dir: &Path, m: &Manifest, pair: usize, method: Method) -> Result<Outcome, String> {
    let p = &m.pairs[pair];
    let model: Model = p.model.parse()?;
    let (r, mv, truth) = load_pair(dir, p)?;
    let t0 = Instant::now();
    let res = register::register(r.view(), mv.view(), &Config::new(method, model));
    let ms = t0.elapsed().as_secs_f64() * 1e3;
    let (rows, cols) = r.dim();
    Ok(match res {
        Ok(reg) => {
            let e = imaging::metrics::mean_shift_error(&reg.transform, &truth, cols, rows)
                .map_err(|e| e.to_string())?;
            Outcome {
                pair,
                method,
                eps: Some(e),
                wrong: reg.converged && e > WRONG_ANSWER_PX,
                ms,
            }
        }
        Err(_) => Outcome {
            pair,
            method,
            eps: None,
            wrong: false,
            ms,
        },
    })
}

/// Thesis Table 3.2(a) (pentagon pair), by sigma 0..6: affine proposed, RANSAC, GD;
/// similarity proposed, FMT.
const THESIS_T32: [[f64; 5]; 7] = [
    [0.10, 0.18, 0.068, 0.06, 1.19],
    [0.18, 0.35, 0.070, 0.11, 1.19],
    [0.31, 0.41, 0.071, 0.18, 1.19],
    [0.46, 1.09, 0.073, 0.29, 1.19],
    [0.52, 0.76, 0.073, 0.33, 1.19],
    [0.59, 0.80, 0.075, 0.38, 1.19],
    [0.65, 1.05, 0.078, 0.45, 1.19],
];

/// Thesis figures for the other sets (proposed, GD, RANSAC), section 3.7.3.
fn thesis_set(set: &str) -> Option<[f64; 3]> {
    match set {
        "varblur" => Some([0.285, 0.379, 0.674]),
        "illum" => Some([0.210, 5.849, 1.391]),
        _ => None,
    }
}

fn cell(s: &Stats) -> String {
    // a method the set's model does not run (RANSAC on similarity pairs)
    if s.n == 0 {
        return "–".into();
    }
    let mut c = format!("{:.4} / {:.4}", s.median, s.mean);
    if s.failures > 0 {
        c.push_str(&format!(" ({} fail)", s.failures));
    }
    if s.wrong > 0 {
        c.push_str(&format!(" ({} WRONG)", s.wrong));
    }
    c
}

/// Runs every method on every pair of the manifest in `dir`; returns the Markdown and
/// the figures for `--check`.
pub fn run(dir: &Path) -> Result<(String, Vec<Figure>), String> {
    let m = read_manifest(&dir.join("manifest.json"))?;
    let jobs: Vec<(usize, Method)> = m
        .pairs
        .iter()
        .enumerate()
        .flat_map(|(i, p)| {
            let model: Model = p.model.parse().unwrap_or(Model::Affine);
            methods_for(&p.set, model).into_iter().map(move |meth| (i, meth))
        })
        .collect();
    let done = AtomicUsize::new(0);
    let t0 = Instant::now();
    // one at a time: a registration parallelises inside, and one timed while the pool
    // runs others would be charged for whatever its idle joins stole
    let outs: Vec<Outcome> = jobs
        .iter()
        .map(|&(i, meth)| {
            let o = run_one(dir, &m, i, meth);
            let k = done.fetch_add(1, Ordering::Relaxed) + 1;
            if k.is_multiple_of(100) {
                eprintln!(
                    "  registration: {k}/{} runs ({:.0} s)",
                    jobs.len(),
                    t0.elapsed().as_secs_f64()
                );
            }
            o
        })
        .collect::<Result<_, _>>()?;

    // group by (set, model, method, sigma)
    let mut groups: BTreeMap<(String, String, &'static str, String), Vec<&Outcome>> = BTreeMap::new();
    for o in &outs {
        let p = &m.pairs[o.pair];
        let key = (
            p.set.clone(),
            p.model.clone(),
            o.method.name(),
            format!("{}", p.degradation.noise_sigma),
        );
        groups.entry(key).or_default().push(o);
    }
    let get = |set: &str, model: &str, meth: Method, sigma: &str| -> Stats {
        groups
            .get(&(set.to_string(), model.to_string(), meth.name(), sigma.to_string()))
            .map(|v| stats(v))
            .unwrap_or_default()
    };
    let mut figures = Vec::new();
    let mut fig = |key: String, value: f64| figures.push(Figure { key, value });
    for ((set, model, meth, sigma), v) in &groups {
        let s = stats(v);
        let base = format!("registration/{set}/{model}/{meth}");
        let sfx = if set == "noise" {
            format!("/s{sigma}")
        } else {
            String::new()
        };
        fig(format!("{base}/median{sfx}"), s.median);
        fig(
            format!("{base}/failure_rate{sfx}"),
            s.failures as f64 / s.n.max(1) as f64,
        );
        fig(format!("{base}/wrong{sfx}"), s.wrong as f64);
    }

    let mut md = String::from(
        "# Registration (thesis ch 3.7)\n\nMean shift error `eps_ms` (eq 3.19, pixels) against the true matrix, \
         `median / mean` over the pairs of each cell; failures (errors) and silent wrong answers \
         (converged with eps_ms > 1 px) counted in brackets. Made by `cargo xtask tables` on the \
         sets of `cargo xtask datasets` (`datasets/registration.toml`). Thesis figures are Table 3.2(a) \
         (pentagon pair) and section 3.7.3.\n\n",
    );

    // Table 3.2 analogue with the CRB
    let sigmas: Vec<String> = m
        .spec
        .sets
        .iter()
        .find(|s| s.name == "noise")
        .map(|s| s.noise.iter().map(|v| format!("{v}")).collect())
        .unwrap_or_default();
    let crb: BTreeMap<String, f64> = sigmas
        .iter()
        .map(|sg| {
            let sigma: f64 = sg.parse().unwrap_or(0.0);
            let mut v: Vec<f64> = m
                .pairs
                .iter()
                .filter(|p| p.set == "noise" && format!("{}", p.degradation.noise_sigma) == *sg)
                .filter_map(|p| {
                    if sigma <= 0.0 {
                        return Some(0.0);
                    }
                    let r = imaging::io::load_grey(dir.join(&p.reference)).ok()?;
                    register::translation_crb(r.view(), sigma, true, true)
                        .ok()
                        .map(|b| b.rms)
                })
                .collect();
            v.sort_by(f64::total_cmp);
            (sg.clone(), v.get(v.len() / 2).copied().unwrap_or(f64::NAN))
        })
        .collect();
    if !sigmas.is_empty() {
        md.push_str("## Noise set (Table 3.2 analogue)\n\nWhite noise sigma on both images, same uniform blur. `CRB`: Cramér–Rao bound on the RMS translation error (median over pairs), and phase's median over it.\n\n");
        md.push_str("| σ | affine phase | affine RANSAC | affine GD | similarity phase | similarity FMT | CRB | phase / CRB | thesis (phase, RANSAC, GD; sim phase, FMT) |\n|---|---|---|---|---|---|---|---|---|\n");
        for (i, sg) in sigmas.iter().enumerate() {
            let ap = get("noise", "affine", Method::Phase, sg);
            let ar = get("noise", "affine", Method::Ransac, sg);
            let ag = get("noise", "affine", Method::Gd, sg);
            let sp = get("noise", "similarity", Method::Phase, sg);
            let sf = get("noise", "similarity", Method::Fmt, sg);
            let c = crb.get(sg).copied().unwrap_or(f64::NAN);
            let ratio = if c > 0.0 {
                format!("{:.2}", ap.median / c)
            } else {
                "–".into()
            };
            let th = THESIS_T32
                .get(i)
                .map(|t| format!("{}, {}, {}; {}, {}", t[0], t[1], t[2], t[3], t[4]))
                .unwrap_or_default();
            fig(format!("registration/noise/crb/s{sg}"), c);
            md.push_str(&format!(
                "| {sg} | {} | {} | {} | {} | {} | {c:.4} | {ratio} | {th} |\n",
                cell(&ap),
                cell(&ar),
                cell(&ag),
                cell(&sp),
                cell(&sf)
            ));
        }
    }

    // the other sets
    md.push_str("\n## Blur, illumination, contrast, combined, projective, large-motion and crop sets\n\nThe `crop` set's moving images are crops of their views (each side 50–90 % of the reference's, at a random offset), so the two images of a pair differ in size.\n\n| set | model | phase | GD | RANSAC | thesis (phase / GD / RANSAC) | phase ms (median) |\n|---|---|---|---|---|---|---|\n");
    for set in &m.spec.sets {
        if set.name == "noise" {
            continue;
        }
        for model in &set.models {
            let sg = format!("{}", set.noise.first().copied().unwrap_or(0.0));
            let (p, g, r) = (
                get(&set.name, model, Method::Phase, &sg),
                get(&set.name, model, Method::Gd, &sg),
                get(&set.name, model, Method::Ransac, &sg),
            );
            let th = thesis_set(&set.name)
                .map(|t| format!("{} / {} / {}", t[0], t[1], t[2]))
                .unwrap_or_else(|| "–".into());
            md.push_str(&format!(
                "| {} | {model} | {} | {} | {} | {th} | {:.1} |\n",
                set.name,
                cell(&p),
                cell(&g),
                cell(&r),
                p.ms
            ));
        }
    }
    md.push_str(&format!(
        "\n{} registrations of {} pairs, one at a time, in {:.0} s on {} cores.\n",
        outs.len(),
        m.pairs.len(),
        t0.elapsed().as_secs_f64(),
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
    ));
    Ok((md, figures))
}
