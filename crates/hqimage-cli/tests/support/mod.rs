//! Shared helpers of the CLI tests.

use std::path::{Path, PathBuf};

/// A fresh scratch folder under the system temp folder, removed when dropped (also
/// when the test fails), so test runs leave nothing behind.
pub struct Scratch(PathBuf);

impl Scratch {
    /// `TMP/{prefix}-{pid}-{name}`, emptied first.
    pub fn new(prefix: &str, name: &str) -> Self {
        let d = std::env::temp_dir().join(format!("{prefix}-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        Scratch(d)
    }
}

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}
