//! Atomic file output: every file the crate and the `unipose9d` binary write goes through
//! [`write_atomic`] (or [`write_atomic_with`]), so a reader never sees a half-written file and a
//! failure never destroys what was there before.
//!
//! The data is written to a temporary file in the destination's folder (`.NAME.tmp-PID-N`, so
//! the rename cannot cross file systems), flushed and `fsync`-ed, then renamed over the
//! destination; the folder is `fsync`-ed after the rename (best effort). On any failure (a full
//! disk, a rename refused, an error from the caller's writer) the temporary file is removed and
//! the destination is left as it was.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::{Error, Result};

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// Removes the temporary file unless disarmed.
struct TempGuard(Option<PathBuf>);

impl Drop for TempGuard {
    fn drop(&mut self) {
        if let Some(p) = self.0.take() {
            let _ = std::fs::remove_file(p);
        }
    }
}

/// The temporary file name used for `path` (same folder, hidden, unique in this process).
fn temp_path(path: &Path) -> Result<PathBuf> {
    let name = path.file_name().ok_or_else(|| {
        Error::invalid(
            format!("output path {}", path.display()),
            "has no file name",
        )
    })?;
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let tmp = format!(".{}.tmp-{}-{n}", name.to_string_lossy(), std::process::id());
    Ok(path.with_file_name(tmp))
}

/// Removes temporary files of `path` left by processes that no longer run (a writer killed with
/// SIGKILL cannot remove its own); Linux only (process ids looked up in `/proc`).
fn remove_stale_temps(path: &Path) {
    let (Some(dir), Some(name)) = (path.parent(), path.file_name()) else {
        return;
    };
    let proc = Path::new("/proc/self");
    if !proc.exists() {
        return;
    }
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    let prefix = format!(".{}.tmp-", name.to_string_lossy());
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let file = e.file_name();
        let file = file.to_string_lossy();
        let Some(rest) = file.strip_prefix(&prefix) else {
            continue;
        };
        let Some(pid) = rest.split('-').next().and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        if pid != std::process::id() && !Path::new("/proc").join(pid.to_string()).exists() {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// Writes `path` atomically with the output of `write` (see the module docs). Errors name `path`.
pub fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    let tmp = temp_path(path)?;
    let file = File::options()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .map_err(|e| Error::io(path, e))?;
    let mut guard = TempGuard(Some(tmp.clone()));
    let mut w = BufWriter::new(file);
    write(&mut w).map_err(|e| Error::io(path, e))?;
    let file = w
        .into_inner()
        .map_err(|e| Error::io(path, e.into_error()))?;
    file.sync_all().map_err(|e| Error::io(path, e))?;
    drop(file);
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))?;
    guard.0 = None;
    remove_stale_temps(path);
    if let Some(dir) = path.parent() {
        let dir = if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            dir
        };
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}

/// Writes `bytes` to `path` atomically (see the module docs).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// The absolute form of `path` for comparisons: canonical when it exists, else its canonical
/// folder joined with its file name.
fn resolved(path: &Path) -> PathBuf {
    if let Ok(p) = path.canonicalize() {
        return p;
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    match (dir.canonicalize(), path.file_name()) {
        (Ok(d), Some(n)) => d.join(n),
        _ => path.to_path_buf(),
    }
}

/// Checks output paths before any work: each `(option, path)` of `outputs` must differ from every
/// input file and from the other outputs (after resolving `..` and links), must not be a folder,
/// and its folder must exist and be writable (a probe file is created there and removed).
/// Errors name the option and the path.
pub fn check_output_paths(inputs: &[&Path], outputs: &[(&str, &Path)]) -> Result<()> {
    let ins: Vec<(PathBuf, &Path)> = inputs.iter().map(|p| (resolved(p), *p)).collect();
    let mut seen: Vec<(PathBuf, &str)> = Vec::new();
    for &(opt, out) in outputs {
        let what = || format!("{opt} {}", out.display());
        let r = resolved(out);
        if let Some((_, input)) = ins.iter().find(|(p, _)| *p == r) {
            return Err(Error::invalid(
                what(),
                format!(
                    "is also an input ({}); refusing to overwrite it",
                    input.display()
                ),
            ));
        }
        if let Some((_, other)) = seen.iter().find(|(p, _)| *p == r) {
            return Err(Error::invalid(
                what(),
                format!("is also given as {other}; each output needs its own file"),
            ));
        }
        if out.is_dir() {
            return Err(Error::invalid(what(), "is a folder, not a file"));
        }
        let probe = temp_path(out).map_err(|_| Error::invalid(what(), "has no file name"))?;
        match File::options().write(true).create_new(true).open(&probe) {
            Ok(_) => {
                let _ = std::fs::remove_file(&probe);
            }
            Err(e) => {
                return Err(Error::invalid(
                    what(),
                    format!("cannot be written: its folder is missing or not writable ({e})"),
                ));
            }
        }
        seen.push((r, opt));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_whole_or_not_at_all() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.json");
        write_atomic(&p, b"first").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"first");
        write_atomic(&p, b"second").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        // A failing writer leaves the old content and no temporary file.
        let err = write_atomic_with(&p, |w| {
            w.write_all(b"partial")?;
            Err(std::io::Error::other("boom"))
        })
        .unwrap_err();
        assert!(err.to_string().contains("out.json"), "{err}");
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1);
        // A rename onto a directory fails and removes the temporary file.
        let d = dir.path().join("sub");
        std::fs::create_dir(&d).unwrap();
        std::fs::write(d.join("x"), b"x").unwrap();
        assert!(write_atomic(&d, b"x").is_err());
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 2);
    }

    #[test]
    fn output_paths_are_checked() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a.png");
        std::fs::write(&a, b"x").unwrap();
        let out = dir.path().join("o.json");
        check_output_paths(&[&a], &[("--out", &out)]).unwrap();
        assert!(!out.exists());
        let same = dir.path().join("sub/../a.png");
        std::fs::create_dir(dir.path().join("sub")).unwrap();
        let e = check_output_paths(&[&a], &[("--out", &same)]).unwrap_err();
        assert!(
            e.to_string().contains("--out") && e.to_string().contains("input"),
            "{e}"
        );
        let e = check_output_paths(&[], &[("--out", &out), ("--overlay", &out)]).unwrap_err();
        assert!(
            e.to_string().contains("--overlay") && e.to_string().contains("--out"),
            "{e}"
        );
        let e = check_output_paths(&[], &[("--out", Path::new("/nonexistent-dir/o"))]).unwrap_err();
        assert!(e.to_string().contains("not writable"), "{e}");
        let e = check_output_paths(&[], &[("--out", dir.path())]).unwrap_err();
        assert!(e.to_string().contains("folder"), "{e}");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
    }

    #[test]
    fn missing_folder_names_the_file() {
        let err = write_atomic(Path::new("/nonexistent-dir/x.json"), b"x").unwrap_err();
        assert!(err.to_string().contains("/nonexistent-dir/x.json"), "{err}");
    }
}
