//! A private shared-memory file of the run, `/dev/shm/<prefix><kind>.<name>`, mapped
//! read-write ([`ShmMap`]): what a futex wake-up word and a drain ring live in.
//!
//! Every process opens it with `O_CREAT | O_NOFOLLOW` (a planted symlink is refused),
//! checks that it is a regular file of this user with mode 0600, and grows it to its
//! length; the zeros of a new file are a valid initial state of both users, so creation
//! needs no handshake. The names hold the run's prefix and its 64 random bits, and the
//! run's cleanup ([`crate::run::RunId::cleanup`]) removes them with its other files.

use core::ptr::NonNull;

use super::TransportError;

/// One shared read-write mapping of a run's file.
pub(super) struct ShmMap {
    ptr: NonNull<u8>,
    len: usize,
}

impl ShmMap {
    /// The path of `<kind>.<name>` of the run `prefix` ('/' in the name as '+').
    pub(super) fn path(prefix: &str, kind: &str, name: &str) -> std::path::PathBuf {
        std::path::Path::new(crate::run::SHM_DIR)
            .join(format!("{prefix}{kind}.{}", name.replace('/', "+")))
    }

    /// Opens (or creates) `<kind>.<name>` of the run `prefix`, at least `len` bytes long,
    /// and maps its first `len` bytes. `wrap` turns an I/O error into the caller's error.
    pub(super) fn open(
        prefix: &str,
        kind: &str,
        name: &str,
        len: usize,
        what: &'static str,
        wrap: impl Fn(std::path::PathBuf, std::io::Error) -> TransportError,
    ) -> Result<ShmMap, TransportError> {
        use std::os::unix::fs::OpenOptionsExt;
        use std::os::unix::io::AsRawFd;
        if name.is_empty() || name.contains(['+', '\0']) || name.len() > 200 {
            return Err(TransportError::InvalidName {
                what,
                name: name.to_owned(),
            });
        }
        let path = Self::path(prefix, kind, name);
        let err = |source| wrap(path.clone(), source);
        // Never through a symlink planted at the path (O_NOFOLLOW fails with ELOOP), and
        // only a regular file of this user that nobody else may open: a file that another
        // user created first is refused, not written into.
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK)
            .open(&path)
            .map_err(|e| {
                if e.raw_os_error() == Some(libc::ELOOP) {
                    err(std::io::Error::other(
                        "is a symbolic link; refusing to follow it (a run's files are never opened through links)",
                    ))
                } else {
                    err(e)
                }
            })?;
        {
            use std::os::unix::fs::MetadataExt;
            let m = file.metadata().map_err(err)?;
            // SAFETY: geteuid has no preconditions and cannot fail.
            let uid = unsafe { libc::geteuid() };
            if !m.file_type().is_file() || m.uid() != uid || m.mode() & 0o077 != 0 {
                return Err(err(std::io::Error::other(format!(
                    "is not a private regular file of this user (uid {}, mode {:04o}); refusing to use it",
                    m.uid(),
                    m.mode() & 0o7777
                ))));
            }
        }
        // Growing to the same length from several processes is harmless; never shrink.
        if file.metadata().map_err(err)?.len() < len as u64 {
            file.set_len(len as u64).map_err(err)?;
        }
        // SAFETY: maps a file of at least `len` bytes, shared, read-write.
        let p = unsafe {
            libc::mmap(
                core::ptr::null_mut(),
                len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(err(std::io::Error::last_os_error()));
        }
        // The mapping outlives the descriptor.
        Ok(ShmMap {
            ptr: NonNull::new(p.cast()).expect("mmap returned a mapping"),
            len,
        })
    }

    /// The start of the mapping (page-aligned).
    #[inline]
    pub(super) fn ptr(&self) -> NonNull<u8> {
        self.ptr
    }
}

impl Drop for ShmMap {
    fn drop(&mut self) {
        // SAFETY: unmaps exactly the mapping made in `open`; nothing refers to it any more.
        unsafe { libc::munmap(self.ptr.as_ptr().cast(), self.len) };
    }
}
