//! The Python interpreter the cantools tests run: `$EPB_PYTHON`, else the
//! project's virtualenv `.venv/bin/python` (made by scripts/install-cantools),
//! else `python3`. Included by path (`#[path = "common/python.rs"]`) so that
//! tests which do not use the model oracle do not compile it.

use std::path::Path;

/// The interpreter to run cantools with (see the module's documentation).
pub fn python() -> String {
    if let Ok(python) = std::env::var("EPB_PYTHON") {
        return python;
    }
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    if venv.exists() {
        return venv.to_string_lossy().into_owned();
    }
    "python3".to_owned()
}
