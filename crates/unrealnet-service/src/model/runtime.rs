//! Locating and loading the ONNX Runtime shared library.
//!
//! `ort` is built with `load-dynamic`: nothing is downloaded at build time and
//! the library is opened when the first model is loaded. The library comes
//! from the PyPI wheel `onnxruntime==`[`ORT_VERSION`] (`bash scripts/setup.sh`
//! extracts it into `vendor/onnxruntime/`). Lookup order:
//! 1. `UNREALNET_ORT_LIB`, then `ORT_DYLIB_PATH` (a path to the `.so`);
//! 2. `vendor/onnxruntime/` under the current directory, beside the
//!    executable and its parents, and under this crate's source directory;
//! 3. `/usr/lib/unrealnet/` (the container image and systemd install).

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The ONNX Runtime release the `ort` crate was pinned against.
pub const ORT_VERSION: &str = "1.31.1";

/// File name of the library inside the wheel.
pub fn library_file_name() -> String {
    format!("libonnxruntime.so.{ORT_VERSION}")
}

/// Where the library is looked for, in order (existing or not).
pub fn candidate_paths() -> Vec<PathBuf> {
    let mut out = Vec::new();
    for var in ["UNREALNET_ORT_LIB", "ORT_DYLIB_PATH"] {
        if let Some(p) = std::env::var_os(var).filter(|v| !v.is_empty()) {
            out.push(PathBuf::from(p));
        }
    }
    let rel = Path::new("vendor/onnxruntime").join(library_file_name());
    if let Ok(cwd) = std::env::current_dir() {
        out.push(cwd.join(&rel));
    }
    if let Ok(exe) = std::env::current_exe() {
        for dir in exe.ancestors().skip(1).take(4) {
            out.push(dir.join(&rel));
        }
    }
    out.push(crate::util::source_tree().join(&rel));
    out.push(Path::new("/usr/lib/unrealnet").join(library_file_name()));
    out
}

/// The first existing candidate, or an error that says how to get one. A
/// path named by `UNREALNET_ORT_LIB` or `ORT_DYLIB_PATH` that is not a file
/// is an error (never a silent fall-back to another library).
pub fn find_library() -> Result<PathBuf> {
    for var in ["UNREALNET_ORT_LIB", "ORT_DYLIB_PATH"] {
        if let Some(p) = std::env::var_os(var).filter(|v| !v.is_empty()) {
            let path = PathBuf::from(p);
            if !path.is_file() {
                return Err(Error::Unavailable {
                    what: format!(
                        "{var} names {}, which is not a file (unset it to use the library from \
                         `bash scripts/setup.sh`)",
                        path.display()
                    ),
                });
            }
            return Ok(path);
        }
    }
    let candidates = candidate_paths();
    if let Some(p) = candidates.iter().find(|p| p.is_file()) {
        return Ok(p.clone());
    }
    let looked: Vec<String> = candidates.iter().map(|p| p.display().to_string()).collect();
    Err(Error::Unavailable {
        what: format!(
            "the ONNX Runtime library {} was not found (looked in: {}). Run `bash scripts/setup.sh` \
             (it extracts it from the PyPI wheel onnxruntime=={ORT_VERSION} into vendor/onnxruntime/) \
             or set UNREALNET_ORT_LIB to the library's path",
            library_file_name(),
            looked.join(", ")
        ),
    })
}

static ENVIRONMENT: OnceLock<std::result::Result<ort::environment::Environment, String>> =
    OnceLock::new();

/// The process's one ONNX Runtime environment, created on first use.
pub fn environment() -> Result<&'static ort::environment::Environment> {
    let env = ENVIRONMENT.get_or_init(|| {
        let path = find_library().map_err(|e| e.to_string())?;
        let builder = ort::init_from(&path).map_err(|e| {
            format!(
                "cannot load the ONNX Runtime library {}: {e}",
                path.display()
            )
        })?;
        builder
            .with_name("unrealnet")
            .build()
            .map_err(|e| format!("cannot create the ONNX Runtime environment: {e}"))
    });
    env.as_ref()
        .map_err(|what| Error::Unavailable { what: what.clone() })
}
