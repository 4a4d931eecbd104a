//! Writing a run's files so that a full disk or a killed process never leaves a
//! half-written one: every file goes to a temporary name beside it and is renamed over
//! the final name once complete ([`write_atomic`]), and the report is written first and
//! last ([`reserve`], [`overwrite_reserved`]): a placeholder of [`RESERVED_BYTES`] holds
//! its place from the start of a run, so that a small, parseable report can still be
//! written into it when the disk filled up meanwhile.

use std::fs::{self, OpenOptions};
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The room a reserved report keeps (bytes): enough for the small report that says what
/// failed.
pub const RESERVED_BYTES: usize = 16 * 1024;

/// A file could not be written; the message names it.
#[derive(Debug, thiserror::Error)]
#[error("cannot write {}: {source}", path.display())]
pub struct WriteError {
    /// The file.
    pub path: PathBuf,
    /// The cause.
    #[source]
    pub source: std::io::Error,
}

fn tmp_name(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// Writes `bytes` to `path` through a temporary file in the same folder, renamed over
/// `path` once complete (and flushed to the file system): readers see the old file or
/// the whole new one, never a part. On failure the temporary file is removed and `path`
/// is left as it was.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    let err = |source| WriteError {
        path: path.to_path_buf(),
        source,
    };
    let tmp = tmp_name(path);
    let r = (|| {
        let mut f = OpenOptions::new().write(true).create_new(true).open(&tmp)?;
        f.write_all(bytes)?;
        f.sync_data()?;
        fs::rename(&tmp, path)
    })();
    if r.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    r.map_err(err)
}

/// Writes the placeholder `json` (one JSON value) to `path`, padded with spaces to
/// [`RESERVED_BYTES`] so that its blocks stay allocated for [`overwrite_reserved`].
pub fn reserve(path: &Path, json: &[u8]) -> Result<(), WriteError> {
    let mut bytes = json.to_vec();
    if bytes.len() < RESERVED_BYTES - 1 {
        bytes.resize(RESERVED_BYTES - 1, b' ');
    }
    bytes.push(b'\n');
    write_atomic(path, &bytes)
}

/// Writes `json` over the start of the existing file `path` (the reserved placeholder)
/// without truncating it first, then cuts the file to its length: no new block is
/// needed as long as `json` fits in the reserved room, so this works on a full disk.
/// A longer `json` is written whole and may fail like any write.
pub fn overwrite_reserved(path: &Path, json: &[u8]) -> Result<(), WriteError> {
    let err = |source| WriteError {
        path: path.to_path_buf(),
        source,
    };
    let mut f = OpenOptions::new().write(true).open(path).map_err(err)?;
    f.seek(SeekFrom::Start(0)).map_err(err)?;
    f.write_all(json).map_err(err)?;
    f.write_all(b"\n").map_err(err)?;
    f.set_len(json.len() as u64 + 1).map_err(err)?;
    f.sync_data().map_err(err)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_writes_replace_whole_and_reserved_reports_shrink() {
        let d = std::env::temp_dir().join(format!("flotilla-unit-files-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        let p = d.join("report.json");
        reserve(&p, br#"{"outcome":"running"}"#).unwrap();
        assert_eq!(fs::metadata(&p).unwrap().len(), RESERVED_BYTES as u64);
        let v: serde_json::Value = serde_json::from_slice(&fs::read(&p).unwrap()).unwrap();
        assert_eq!(v["outcome"], "running");
        overwrite_reserved(&p, br#"{"outcome":"failed: x"}"#).unwrap();
        let v: serde_json::Value = serde_json::from_slice(&fs::read(&p).unwrap()).unwrap();
        assert_eq!(v["outcome"], "failed: x");
        write_atomic(&p, b"{}").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"{}");
        // Nothing temporary is left behind.
        assert_eq!(fs::read_dir(&d).unwrap().count(), 1);
        let e = write_atomic(&d.join("no/such/file"), b"x").unwrap_err();
        assert!(e.to_string().contains("no/such/file"), "{e}");
        fs::remove_dir_all(&d).unwrap();
    }
}
