//! `cargo xtask tables --check`: measured figures against `datasets/bounds.toml`.
//!
//! ```toml
//! [[bound]]
//! key = "registration/noise/affine/phase/median/s3"   # a figure's key as the tables print it
//! max = 0.03                                           # and/or: min = ...
//! ```

use std::path::Path;

use serde::Deserialize;

/// One measured figure of a table.
#[derive(Debug, Clone)]
pub struct Figure {
    /// Unique key, `table/set/.../statistic`.
    pub key: String,
    /// The measured value.
    pub value: f64,
}

#[derive(Debug, Deserialize)]
struct Bound {
    key: String,
    #[serde(default)]
    max: Option<f64>,
    #[serde(default)]
    min: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
struct BoundsFile {
    #[serde(default)]
    bound: Vec<Bound>,
}

/// Compares `figures` against the bounds file; returns one line per miss (a bound whose
/// figure is missing, NaN, above `max` or below `min`). With `table`, only the bounds of
/// that table (keys `table/...`) are checked.
pub fn check(figures: &[Figure], path: &Path, table: Option<&str>) -> Result<Vec<String>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let file: BoundsFile = toml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut misses = Vec::new();
    let prefix = table.map(|t| format!("{t}/"));
    for b in file
        .bound
        .iter()
        .filter(|b| prefix.as_ref().is_none_or(|p| b.key.starts_with(p.as_str())))
    {
        match figures.iter().find(|f| f.key == b.key) {
            None => misses.push(format!("{}: not measured", b.key)),
            Some(f) if f.value.is_nan() => misses.push(format!("{}: NaN", b.key)),
            Some(f) => {
                if let Some(max) = b.max
                    && f.value > max
                {
                    misses.push(format!("{}: {:.4} > max {max}", b.key, f.value));
                }
                if let Some(min) = b.min
                    && f.value < min
                {
                    misses.push(format!("{}: {:.4} < min {min}", b.key, f.value));
                }
            }
        }
    }
    Ok(misses)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn misses_are_reported() {
        let p = std::env::temp_dir().join(format!("hqimage-bounds-{}.toml", std::process::id()));
        std::fs::write(&p, "[[bound]]\nkey = \"a\"\nmax = 1.0\n[[bound]]\nkey = \"b\"\nmin = 2.0\n[[bound]]\nkey = \"c\"\nmax = 1.0\n").unwrap();
        let figs = [
            Figure {
                key: "a".into(),
                value: 0.5,
            },
            Figure {
                key: "b".into(),
                value: 1.0,
            },
        ];
        let m = check(&figs, &p, None).unwrap();
        assert_eq!(m.len(), 2, "{m:?}");
        assert!(m[0].starts_with("b:") && m[1].starts_with("c:"));
        assert!(check(&figs, &p, Some("a")).unwrap().is_empty());
        std::fs::remove_file(&p).unwrap();
    }
}
