//! Atomic writes: every output goes to a temporary file in the destination's
//! directory and is renamed over the destination only once it is complete and
//! flushed, so an interrupted run never leaves a half-written file that a
//! later run would take for finished work.
use crate::{error::DataError, error::Result};
use std::io::{BufWriter, Write};
use std::path::Path;

/// Temporaries are `.imface-XXXXXX.tmp` in the destination's directory.
const TEMP_PREFIX: &str = ".imface-";
const TEMP_SUFFIX: &str = ".tmp";

/// A directory built under this name beside its destination and renamed over it once
/// complete (a model directory: `imface_run::export`), `.imface-export-XXXXXX`.
pub const STAGED_DIR_PREFIX: &str = ".imface-export-";

/// Removes the temporaries a killed writer left in `dir` (not below it): temporary files and
/// staged directories, and returns how many. Call it where a job starts (re)writing a
/// directory it owns, never where another process may be writing at the same time.
pub fn remove_stale_temporaries(dir: &Path) -> Result<usize> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(DataError::io(dir, e)),
    };
    let mut removed = 0;
    for entry in entries {
        let entry = entry.map_err(|e| DataError::io(dir, e))?;
        let name = entry.file_name();
        let name = name.to_string_lossy();
        let path = entry.path();
        if name.starts_with(TEMP_PREFIX) && name.ends_with(TEMP_SUFFIX) && path.is_file() {
            std::fs::remove_file(&path).map_err(|e| DataError::io(&path, e))?;
            removed += 1;
        } else if name.starts_with(STAGED_DIR_PREFIX) && path.is_dir() {
            std::fs::remove_dir_all(&path).map_err(|e| DataError::io(&path, e))?;
            removed += 1;
        }
    }
    if removed > 0 {
        tracing::info!(dir = %dir.display(), removed, "removed temporaries of an interrupted run");
    }
    Ok(removed)
}

/// Calls `fill` with a buffered writer on a temporary file next to `path`,
/// then renames it to `path`. On any error the temporary file is removed and
/// `path` is left untouched.
pub fn write_atomic(
    path: &Path,
    fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    let mut builder = tempfile::Builder::new();
    builder.prefix(TEMP_PREFIX).suffix(TEMP_SUFFIX);
    // The temporary's mode survives the rename: ask for 0666 (less the umask, as for any
    // new file) instead of tempfile's private 0600.
    #[cfg(unix)]
    builder.permissions(std::os::unix::fs::PermissionsExt::from_mode(0o666));
    let tmp = builder
        .tempfile_in(dir)
        .map_err(|e| DataError::io(dir, e))?;
    let mut w = BufWriter::new(tmp);
    fill(&mut w)
        .and_then(|_| w.flush())
        .map_err(|e| DataError::io(path, e))?;
    let tmp = w
        .into_inner()
        .map_err(|e| DataError::io(path, e.into_error()))?;
    tmp.as_file()
        .sync_all()
        .map_err(|e| DataError::io(path, e))?;
    tmp.persist(path)
        .map_err(|e| DataError::io(path, e.error))?;
    Ok(())
}

/// Atomically writes bytes.
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic(path, |w| w.write_all(bytes))
}

/// Atomically writes a value as pretty JSON.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| DataError::invalid(path, format!("cannot serialise JSON: {e}")))?;
    write_bytes(path, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failed_write_leaves_the_old_file_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.txt");
        write_bytes(&path, b"finished work").unwrap();
        let err = write_atomic(&path, |w| {
            w.write_all(b"half")?;
            Err(std::io::Error::other("killed"))
        });
        assert!(err.is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"finished work");
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1, "temporary file left behind");
    }

    #[cfg(unix)]
    #[test]
    fn outputs_get_the_mode_of_any_new_file() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let plain = dir.path().join("plain");
        std::fs::File::create(&plain).unwrap();
        let atomic = dir.path().join("atomic");
        write_bytes(&atomic, b"x").unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&atomic), mode(&plain));
        assert_ne!(
            mode(&plain) & 0o044,
            0,
            "the test's umask hides group/other reads"
        );
    }

    #[test]
    fn stale_temporaries_are_removed_and_nothing_else() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(".imface-abc123.tmp"), b"half").unwrap();
        std::fs::write(dir.path().join("surface.npy"), b"done").unwrap();
        std::fs::write(dir.path().join("notes.tmp"), b"the user's").unwrap();
        // A model directory a killed export was staging, with its own half-written file.
        let staged = dir.path().join(".imface-export-x1y2z3");
        std::fs::create_dir(&staged).unwrap();
        std::fs::write(staged.join(".imface-q.tmp"), b"half").unwrap();
        std::fs::create_dir(dir.path().join("model")).unwrap();
        assert_eq!(remove_stale_temporaries(dir.path()).unwrap(), 2);
        let mut names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        assert_eq!(names, ["model", "notes.tmp", "surface.npy"]);
        assert_eq!(
            remove_stale_temporaries(&dir.path().join("absent")).unwrap(),
            0
        );
    }
}
