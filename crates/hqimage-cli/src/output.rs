//! Safe output writing (DESIGN.md): an output is written to a temporary name beside it
//! and renamed when complete; an existing file is replaced only with `--force`; an
//! input is never written.

use std::path::{Path, PathBuf};

use crate::error::{CliError, CliResult};

/// Checks, before any work is done, that `out` may be written: it is none of `inputs`
/// (compared after resolving the paths) and does not exist unless `force`.
pub fn check_output(out: &Path, inputs: &[&Path], force: bool) -> CliResult<()> {
    let out_abs = resolve(out);
    for input in inputs {
        if resolve(input) == out_abs {
            return Err(CliError::Usage(format!(
                "refusing to write {}: it is also an input",
                out.display()
            )));
        }
    }
    if out.exists() && !force {
        return Err(CliError::Usage(format!(
            "{} exists; pass --force to replace it",
            out.display()
        )));
    }
    Ok(())
}

/// The path made absolute and, where it exists, canonical (so `./a.png` and `a.png`
/// compare equal; a file that does not exist yet is resolved through its parent).
fn resolve(p: &Path) -> PathBuf {
    if let Ok(c) = p.canonicalize() {
        return c;
    }
    let abs = std::env::current_dir()
        .map(|d| d.join(p))
        .unwrap_or_else(|_| p.to_path_buf());
    match (abs.parent().and_then(|d| d.canonicalize().ok()), abs.file_name()) {
        (Some(dir), Some(name)) => dir.join(name),
        _ => abs,
    }
}

/// Writes `out` through `write`, which receives a temporary path beside `out` with the
/// same extension (so format-by-extension encoders work). The temporary file is renamed
/// over `out` only when `write` succeeds, and removed otherwise.
pub fn write_atomic<F>(out: &Path, write: F) -> CliResult<()>
where
    F: FnOnce(&Path) -> CliResult<()>,
{
    let dir = out
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or_else(|| Path::new("."));
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "output".into());
    let ext = out
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    let tmp = dir.join(format!(".{stem}.partial-{}{ext}", std::process::id()));
    if let Err(e) = write(&tmp) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, out).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        CliError::Processing(format!("cannot rename into {}: {e}", out.display()))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_input_and_existing_output() {
        let dir = std::env::temp_dir().join(format!("hqimage-out-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let a = dir.join("a.png");
        std::fs::write(&a, b"x").unwrap();
        assert!(check_output(&a, &[&a], true).is_err());
        assert!(check_output(&a, &[], false).is_err());
        assert!(check_output(&a, &[], true).is_ok());
        assert!(check_output(&dir.join("b.png"), &[&a], false).is_ok());
        // a failed write leaves neither the output nor the temporary file
        let b = dir.join("b.png");
        let r = write_atomic(&b, |tmp| {
            std::fs::write(tmp, b"half").unwrap();
            Err(CliError::Processing("boom".into()))
        });
        assert!(r.is_err() && !b.exists());
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
