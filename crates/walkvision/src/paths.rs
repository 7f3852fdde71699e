//! Paths given on the command line.

use std::path::{Path, PathBuf};

/// `path` as given when it exists (or is absolute); otherwise the same path under the
/// workspace root, so that `robots/...` and `scenarios/...` work from any directory of a
/// source checkout.
pub fn resolve(path: &Path) -> PathBuf {
    if path.is_absolute() || path.exists() {
        return path.to_path_buf();
    }
    let alt = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(path);
    if alt.exists() {
        alt
    } else {
        path.to_path_buf()
    }
}
