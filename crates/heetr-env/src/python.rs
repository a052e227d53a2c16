//! Finding the interpreter and the `heetr_env` package.

use std::path::{Path, PathBuf};

use crate::error::{EnvError, Result};

/// Where the server's Python and package come from.
#[derive(Debug, Clone)]
pub struct PythonEnv {
    pub python: PathBuf,
    /// The repository's `python/` folder (put on PYTHONPATH), when found.
    pub package_dir: Option<PathBuf>,
}

/// The repository root at or above `start`: a folder holding `python/heetr_env/server.py`.
pub fn find_repo_root(start: &Path) -> Option<PathBuf> {
    start
        .ancestors()
        .find(|d| {
            d.join("python")
                .join("heetr_env")
                .join("server.py")
                .is_file()
        })
        .map(Path::to_path_buf)
}

fn start_points() -> Vec<PathBuf> {
    let mut v = Vec::new();
    if let Ok(cwd) = std::env::current_dir() {
        v.push(cwd);
    }
    if let Ok(exe) = std::env::current_exe() {
        if let Some(dir) = exe.canonicalize().unwrap_or(exe).parent() {
            v.push(dir.to_path_buf());
        }
    }
    v
}

/// Resolve the interpreter: `explicit` (the `--python` flag), else `HEETR_PYTHON`, else
/// `.venv/bin/python` in the repository found by walking up from the current directory and from
/// the executable's location. The package folder is found the same way.
pub fn discover(explicit: Option<&Path>) -> Result<PythonEnv> {
    let roots: Vec<PathBuf> = start_points()
        .iter()
        .filter_map(|s| find_repo_root(s))
        .collect();
    let package_dir = roots.first().map(|r| r.join("python"));
    let given = explicit
        .map(|p| (p.to_path_buf(), "--python".to_string()))
        .or_else(|| {
            std::env::var_os("HEETR_PYTHON")
                .filter(|s| !s.is_empty())
                .map(|s| (PathBuf::from(s), "HEETR_PYTHON".into()))
        });
    if let Some((path, origin)) = given {
        // A bare name like `python3` is looked up on PATH by the OS at spawn time.
        if path.components().count() > 1 && !path.exists() {
            return Err(EnvError::PythonMissing { path, origin });
        }
        return Ok(PythonEnv {
            python: path,
            package_dir,
        });
    }
    let mut searched = Vec::new();
    for root in &roots {
        let py = root.join(".venv").join("bin").join("python");
        if py.exists() {
            return Ok(PythonEnv {
                python: py,
                package_dir: Some(root.join("python")),
            });
        }
        if !searched.contains(&py) {
            searched.push(py);
        }
    }
    Err(EnvError::PythonNotFound { searched })
}
