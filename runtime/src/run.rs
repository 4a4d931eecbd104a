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

/// The environment variable that moves [`runs_dir`] elsewhere (tests give each run its
/// own; the folder is checked as the default one is).
pub const RUNS_DIR_ENV: &str = "FLOTILLA_RUNS_DIR";

/// Folder that holds the root folders of this user's runs: `/tmp/flotilla-<euid>`, one per
/// user, so that runs of different users on one machine never share (or fail to create)
/// it; `$FLOTILLA_RUNS_DIR` instead when set. [`ensure_runs_dir`] creates and checks it.
pub fn runs_dir() -> PathBuf {
    if let Some(d) = std::env::var_os(RUNS_DIR_ENV).filter(|d| !d.is_empty()) {
        return PathBuf::from(d);
    }
    // SAFETY: geteuid has no preconditions and cannot fail.
    let uid = unsafe { libc::geteuid() };
    PathBuf::from(format!("/tmp/flotilla-{uid}"))
}

/// Why the folder of the runs' roots cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum RunsDirError {
    /// It could not be created or examined.
    #[error("run folder {}: {source}", path.display())]
    Io {
        /// The folder.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// It exists but is not a private folder of this user (another user could read,
    /// replace or rename a run's files in it).
    #[error("run folder {}: {why}; refusing to use it (remove it, or set {RUNS_DIR_ENV} to a private folder)", path.display())]
    Unsafe {
        /// The folder.
        path: PathBuf,
        /// What is wrong with it.
        why: String,
    },
}

/// Creates [`runs_dir`] with mode 0700 (a symlink or file at its path is never followed)
/// or, if it exists, checks that it is a real folder owned by this user, and closes it to
/// group and others (with a warning) if it was open. Returns the folder.
pub fn ensure_runs_dir() -> Result<PathBuf, RunsDirError> {
    let path = runs_dir();
    check_private_dir(&path, true)?;
    Ok(path)
}

/// Creates `path` (mode 0700, `mkdir` never follows a symlink) when `create`, then checks
/// with `lstat` that it is a folder, not a symlink, owned by the effective user, and
/// without group or other permission bits (with `create`, such bits of this user's own
/// folder are cleared instead, with a warning).
pub fn check_private_dir(path: &Path, create: bool) -> Result<(), RunsDirError> {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt};
    let io = |source| RunsDirError::Io {
        path: path.to_path_buf(),
        source,
    };
    if create {
        match fs::DirBuilder::new().mode(0o700).create(path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
            Err(e) => return Err(io(e)),
        }
    }
    let m = path.symlink_metadata().map_err(io)?;
    let unsafe_ = |why: String| RunsDirError::Unsafe {
        path: path.to_path_buf(),
        why,
    };
    if m.file_type().is_symlink() {
        return Err(unsafe_("is a symbolic link".into()));
    }
    if !m.is_dir() {
        return Err(unsafe_("is not a folder".into()));
    }
    // SAFETY: geteuid has no preconditions and cannot fail.
    let uid = unsafe { libc::geteuid() };
    if m.uid() != uid {
        return Err(unsafe_(format!(
            "is owned by uid {}, not by this user (uid {uid})",
            m.uid()
        )));
    }
    if m.mode() & 0o077 != 0 && create {
        // This user's own folder, made open by an earlier version or by hand: closing it
        // is safe (the runs in it are this user's) and spares an upgrade a refusal.
        use std::os::unix::fs::PermissionsExt;
        fs::set_permissions(path, fs::Permissions::from_mode(0o700)).map_err(io)?;
        eprintln!(
            "flotilla: warning: run folder {} had mode {:04o}; set it to 0700 (group and others may not use it)",
            path.display(),
            m.mode() & 0o7777
        );
        return Ok(());
    }
    if m.mode() & 0o077 != 0 {
        return Err(unsafe_(format!(
            "has mode {:04o}: group or others may use it (0700 is required)",
            m.mode() & 0o7777
        )));
    }
    Ok(())
}

/// The environment variable that hands a task process its run's prefix (instead of the
/// command line, which every user of the machine can read in `ps`).
pub const RUN_PREFIX_ENV: &str = "FLOTILLA_RUN_PREFIX";

/// The environment variable that hands a task process its run's root folder.
pub const RUN_ROOT_ENV: &str = "FLOTILLA_RUN_ROOT";

/// Where POSIX shared memory objects live on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// Longest tag kept in a prefix (longer tags are cut).
pub const MAX_TAG_LEN: usize = 8;

/// The most bytes a run's root path and prefix may take together: iceoryx2's listener
/// socket `<root>/<prefix><30-digit port id>.event` must fit a Unix socket path (107
/// bytes and a NUL). The port id is a u128 in decimal whose top word is a per-process
/// counter: 30 to 33 digits for up to 10^4 ports of one process.
pub const MAX_SOCKET_NAME_BUDGET: usize = 107 - 1 - 33 - ".event".len();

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
    /// per-process counter and 32 random bits (so that another user cannot create a run's
    /// shared-memory files before it does); the root is `<runs_dir()>/fl-<pid>-<counter><16
    /// of those bits>`: inside the private [`runs_dir`] its name need not be hard to guess,
    /// and it leaves out the tag (any run of a launcher that is gone is stale).
    ///
    /// The root is kept short on purpose: iceoryx2 names a listener's Unix socket
    /// `<root>/<prefix><port id>.event`, and a Unix socket path holds at most 107 bytes
    /// ([`MAX_SOCKET_NAME_BUDGET`] is what root and prefix may take together).
    pub fn new_unique(tag: &str) -> RunId {
        let tag = sanitize_tag(tag);
        let pid = std::process::id();
        let counter = COUNTER.fetch_add(1, Ordering::Relaxed);
        let random = random_u64() as u32;
        let prefix = format!("fl{tag}-{pid:x}-{counter:x}{random:08x}_");
        let root = runs_dir().join(format!("fl-{pid:x}-{counter:x}{:04x}", random & 0xffff));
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
/// Scans `/dev/shm` and [`runs_dir`] for names of the form `fl<tag>-<pid>-...` (and, in
/// [`runs_dir`], the roots `fl-<pid>-...` of runs of any tag) and removes those whose pid
/// does not name a live process. Runs of live launchers (including this process) are left
/// alone. Returns the removed paths.
pub fn cleanup_stale(tag: &str) -> Vec<PathBuf> {
    let tag = sanitize_tag(tag);
    let mut removed = Vec::new();
    for (dir, roots) in [(PathBuf::from(SHM_DIR), false), (runs_dir(), true)] {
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
            let ours = entry_tag == tag || (roots && entry_tag.is_empty());
            if !ours || pid_alive(pid) {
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

fn random_u64() -> u64 {
    let mut buf = [0u8; 8];
    // SAFETY: buf is valid for 8 bytes of writes.
    let n = unsafe { libc::getrandom(buf.as_mut_ptr().cast(), buf.len(), 0) };
    if n == buf.len() as isize {
        u64::from_ne_bytes(buf)
    } else {
        // getrandom unavailable (it blocks only until the pool is first ready): the pid and
        // counter still make the prefix unique within this machine; mix in the clock.
        let t = crate::clock::now_ns();
        t ^ t.rotate_left(29) ^ 0x9e37_79b9_7f4a_7c15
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
        // 32 random bits: 8 hex digits after the counter.
        let tail = a.prefix.rsplit('-').next().unwrap().trim_end_matches('_');
        assert!(tail.len() >= 9, "{}", a.prefix);
        // The longest tag, with the largest pid Linux gives (2^22, 6 hex digits; this
        // process's is at most that long) and a counter of 2 digits, fits a socket path
        // in the default runs folder.
        let c = RunId::new_unique("abcdefghij");
        let pid_digits = format!("{:x}", std::process::id()).len();
        let extra = (6 - pid_digits.min(6)) + 1;
        let used = c.root.as_os_str().len() + c.prefix.len() + 2 * extra;
        if std::env::var_os(RUNS_DIR_ENV).is_none() {
            assert!(
                used <= MAX_SOCKET_NAME_BUDGET,
                "root {:?} and prefix {:?} take {used} bytes, more than {MAX_SOCKET_NAME_BUDGET}",
                c.root,
                c.prefix
            );
        }
    }

    #[test]
    fn a_shared_or_foreign_runs_dir_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let base = std::env::temp_dir().join(format!("flotilla-unit-rd-{}", std::process::id()));
        let _ = fs::remove_dir_all(&base);
        fs::create_dir_all(&base).unwrap();
        let fresh = base.join("fresh");
        check_private_dir(&fresh, true).unwrap();
        let mode = fresh.symlink_metadata().unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o700);
        let open = base.join("open");
        fs::create_dir(&open).unwrap();
        fs::set_permissions(&open, fs::Permissions::from_mode(0o777)).unwrap();
        // Checked only: refused, naming the mode.
        let e = check_private_dir(&open, false).unwrap_err().to_string();
        assert!(e.contains("0777") && e.contains("refusing"), "{e}");
        // This user's own: closed to 0700, then used.
        check_private_dir(&open, true).unwrap();
        let mode = open.symlink_metadata().unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o700);
        // Another user's: refused (only root can make one here).
        // SAFETY: geteuid has no preconditions and cannot fail.
        if unsafe { libc::geteuid() } == 0 {
            let foreign = base.join("foreign");
            fs::create_dir(&foreign).unwrap();
            std::os::unix::fs::chown(&foreign, Some(65534), Some(65534)).unwrap();
            let e = check_private_dir(&foreign, true).unwrap_err().to_string();
            assert!(
                e.contains("owned by uid 65534") && e.contains("refusing"),
                "{e}"
            );
        }
        let file = base.join("file");
        fs::write(&file, b"x").unwrap();
        let e = check_private_dir(&file, true).unwrap_err().to_string();
        assert!(e.contains("not a folder"), "{e}");
        let link = base.join("link");
        std::os::unix::fs::symlink(&fresh, &link).unwrap();
        let e = check_private_dir(&link, true).unwrap_err().to_string();
        assert!(e.contains("symbolic link"), "{e}");
        fs::remove_dir_all(&base).unwrap();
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
        // A root of the short form (no tag) of a dead launcher is stale for every tag.
        let dead_root = runs_dir().join(format!("fl-{:x}-2abcd", 0x7fff_fff0u32));
        fs::create_dir_all(&dead_root).unwrap();
        let removed = cleanup_stale("unitst");
        assert!(removed.contains(&dead.root), "{removed:?}");
        assert!(removed.contains(&dead_root), "{removed:?}");
        assert!(!dead_root.exists());
        assert!(dead.leftovers().is_empty());
        assert_eq!(live.leftovers().len(), 2);
        live.cleanup();
        assert!(live.leftovers().is_empty());
    }
}
