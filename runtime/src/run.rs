//! Run isolation: a unique iceoryx2 file prefix and root folder per run, and their cleanup.
//!
//! Every iceoryx2 node of a run is built with `global.prefix = RunId::prefix` and its root
//! path set to `RunId::root`, so parallel runs and parallel tests never see each other, and
//! everything a run leaves behind can be found by name:
//!
//! * shared memory segments `/dev/shm/<prefix>*` (service data segments, dynamic configs,
//!   connections, event bitsets, node monitors),
//! * the root folder (static service and node details, unix datagram sockets of events).
//!
//! A prefix looks like `fl<tag>-<launcher pid hex>-<counter hex><random hex>_`. The launcher
//! pid is encoded so that [`cleanup_stale`] can remove what an earlier run left after it was
//! killed (SIGKILL runs no destructor) once that launcher no longer exists.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};

/// Folder that holds the root folders of this user's runs: `/tmp/flotilla-<euid>`, one per
/// user, so that runs of different users on one machine never share (or fail to create)
/// it.
pub fn runs_dir() -> PathBuf {
    // SAFETY: geteuid has no preconditions and cannot fail.
    let uid = unsafe { libc::geteuid() };
    PathBuf::from(format!("/tmp/flotilla-{uid}"))
}

/// Where POSIX shared memory objects live on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// Longest tag kept in a prefix (longer tags are cut).
pub const MAX_TAG_LEN: usize = 8;

static COUNTER: AtomicU32 = AtomicU32::new(0);

/// Identity of one run: the iceoryx2 file prefix and the root folder shared by all of its
/// processes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunId {
    /// iceoryx2 `global.prefix`: every shared-memory file of the run starts with it.
    pub prefix: String,
    /// iceoryx2 root path: static service/node details and event sockets live below it.
    pub root: PathBuf,
}

impl RunId {
    /// A fresh, unique run identity for the calling process acting as launcher.
    ///
    /// `tag` (letters and digits only, others dropped, at most [`MAX_TAG_LEN`] kept) groups
    /// runs of one kind for [`cleanup_stale`]. The prefix encodes this process's pid, a
    /// per-process counter and a random number; the root is `<runs_dir()>/<prefix>`.
    pub fn new_unique(tag: &str) -> RunId {
        let tag = sanitize_tag(tag);
        let pid = std::process::id();
        let counter = COUNTER.fetch_add(1, Ordering::Relaxed);
        let random = random_u16();
        let prefix = format!("fl{tag}-{pid:x}-{counter:x}{random:04x}_");
        let root = runs_dir().join(prefix.trim_end_matches('_'));
        RunId { prefix, root }
    }

    /// Rebuilds a run identity handed over by a launcher (e.g. on a child's command line).
    pub fn from_parts(prefix: impl Into<String>, root: impl Into<PathBuf>) -> RunId {
        RunId {
            prefix: prefix.into(),
            root: root.into(),
        }
    }

    /// Pid of the launcher encoded in the prefix, if the prefix has Flotilla's form.
    pub fn launcher_pid(&self) -> Option<u32> {
        parse_prefix(&self.prefix).map(|(_, pid)| pid)
    }

    /// Removes `/dev/shm/<prefix>*` and the root folder. Errors are ignored (something else
    /// may be removing the same files); check [`RunId::leftovers`] for what remains.
    pub fn cleanup(&self) {
        for path in shm_entries_with_prefix(&self.prefix) {
            let _ = remove_any(&path);
        }
        if self.root.exists() {
            let _ = remove_any(&self.root);
        }
    }

    /// Everything of this run that still exists: `/dev/shm/<prefix>*` and the root folder.
    pub fn leftovers(&self) -> Vec<PathBuf> {
        let mut out = shm_entries_with_prefix(&self.prefix);
        if self.root.symlink_metadata().is_ok() {
            out.push(self.root.clone());
        }
        out
    }
}

/// Removes the leftovers of earlier runs tagged `tag` whose launcher no longer exists.
///
/// Scans `/dev/shm` and [`runs_dir`] for names of the form `fl<tag>-<pid>-...` and removes
/// those whose pid does not name a live process. Runs of live launchers (including this
/// process) are left alone. Returns the removed paths.
pub fn cleanup_stale(tag: &str) -> Vec<PathBuf> {
    let tag = sanitize_tag(tag);
    let mut removed = Vec::new();
    for dir in [PathBuf::from(SHM_DIR), runs_dir()] {
        let Ok(entries) = fs::read_dir(&dir) else {
            continue;
        };
        for entry in entries.flatten() {
            let name = entry.file_name();
            let Some(name) = name.to_str() else {
                continue;
            };
            let Some((entry_tag, pid)) = parse_prefix(name) else {
                continue;
            };
            if entry_tag != tag || pid_alive(pid) {
                continue;
            }
            let path = entry.path();
            if remove_any(&path).is_ok() {
                removed.push(path);
            }
        }
    }
    removed
}

/// True when `pid` names an existing process (zombies included).
pub fn pid_alive(pid: u32) -> bool {
    if pid == 0 || pid > i32::MAX as u32 {
        return false;
    }
    // SAFETY: signal 0 only checks for existence and permission.
    let rc = unsafe { libc::kill(pid as libc::pid_t, 0) };
    rc == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// Splits `fl<tag>-<pid hex>-...` into tag and pid.
fn parse_prefix(name: &str) -> Option<(&str, u32)> {
    let rest = name.strip_prefix("fl")?;
    let mut parts = rest.splitn(3, '-');
    let tag = parts.next()?;
    let pid = parts.next()?;
    let _tail = parts.next()?;
    if !tag.chars().all(|c| c.is_ascii_alphanumeric()) || pid.is_empty() {
        return None;
    }
    let pid = u32::from_str_radix(pid, 16).ok()?;
    Some((tag, pid))
}

fn sanitize_tag(tag: &str) -> String {
    tag.chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .map(|c| c.to_ascii_lowercase())
        .take(MAX_TAG_LEN)
        .collect()
}

fn shm_entries_with_prefix(prefix: &str) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if prefix.is_empty() {
        return out;
    }
    if let Ok(entries) = fs::read_dir(SHM_DIR) {
        for entry in entries.flatten() {
            if entry
                .file_name()
                .to_str()
                .is_some_and(|n| n.starts_with(prefix))
            {
                out.push(entry.path());
            }
        }
    }
    out.sort();
    out
}

fn remove_any(path: &Path) -> std::io::Result<()> {
    match path.symlink_metadata() {
        Ok(m) if m.is_dir() => fs::remove_dir_all(path),
        Ok(_) => fs::remove_file(path),
        Err(e) => Err(e),
    }
}

fn random_u16() -> u16 {
    let mut buf = [0u8; 2];
    // SAFETY: buf is valid for 2 bytes of writes.
    let n = unsafe { libc::getrandom(buf.as_mut_ptr().cast(), buf.len(), libc::GRND_NONBLOCK) };
    if n == buf.len() as isize {
        u16::from_ne_bytes(buf)
    } else {
        // Entropy pool not ready: the pid and counter already make the prefix unique within
        // this machine; mix in the clock for good measure.
        (crate::clock::now_ns() ^ (crate::clock::now_ns() >> 17)) as u16
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefixes_are_unique_and_parse() {
        let a = RunId::new_unique("unit-Test!");
        let b = RunId::new_unique("unit-Test!");
        assert_ne!(a.prefix, b.prefix);
        assert_ne!(a.root, b.root);
        assert!(a.prefix.starts_with("flunittest-"));
        assert!(a.prefix.ends_with('_'));
        assert_eq!(a.launcher_pid(), Some(std::process::id()));
        assert!(a.root.starts_with(runs_dir()));
        assert!(
            a.root.as_os_str().len() < 48,
            "root kept short: {:?}",
            a.root
        );
    }

    #[test]
    fn parse_rejects_foreign_names() {
        assert_eq!(parse_prefix("iox2_abc"), None);
        assert_eq!(parse_prefix("flx-zz-1_"), None);
        assert_eq!(parse_prefix("flx-1a-"), Some(("x", 0x1a)));
    }

    #[test]
    fn cleanup_removes_shm_and_root() {
        let run = RunId::new_unique("unitcl");
        fs::create_dir_all(run.root.join("sub")).unwrap();
        fs::write(run.root.join("sub/f"), b"x").unwrap();
        let shm = Path::new(SHM_DIR).join(format!("{}abc.dyn", run.prefix));
        fs::write(&shm, b"x").unwrap();
        assert_eq!(run.leftovers().len(), 2);
        run.cleanup();
        assert!(run.leftovers().is_empty(), "{:?}", run.leftovers());
    }

    #[test]
    fn cleanup_stale_removes_dead_launchers_only() {
        // A pid that cannot exist (above pid_max's hard limit of 2^22).
        let dead = RunId::from_parts(
            format!("flunitst-{:x}-1_", 0x7fff_fff0u32),
            runs_dir().join(format!("flunitst-{:x}-1", 0x7fff_fff0u32)),
        );
        let live = RunId::new_unique("unitst");
        for run in [&dead, &live] {
            fs::create_dir_all(&run.root).unwrap();
            fs::write(Path::new(SHM_DIR).join(format!("{}x", run.prefix)), b"x").unwrap();
        }
        let removed = cleanup_stale("unitst");
        assert_eq!(removed.len(), 2, "{removed:?}");
        assert!(dead.leftovers().is_empty());
        assert_eq!(live.leftovers().len(), 2);
        live.cleanup();
        assert!(live.leftovers().is_empty());
    }
}
