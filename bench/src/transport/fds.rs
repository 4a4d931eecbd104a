//! The socket and pipe descriptors, created by the ping side and inherited by the peer,
//! and the `fcntl` flags set on them.

use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};

use anyhow::{bail, Context, Result};

pub(super) fn errno() -> std::io::Error {
    std::io::Error::last_os_error()
}

pub(super) fn set_nonblocking(fd: RawFd, on: bool) -> Result<()> {
    // SAFETY: plain fcntl calls on a descriptor we own.
    unsafe {
        let flags = libc::fcntl(fd, libc::F_GETFL);
        if flags < 0 {
            bail!("fcntl(F_GETFL): {}", errno());
        }
        let want = if on {
            flags | libc::O_NONBLOCK
        } else {
            flags & !libc::O_NONBLOCK
        };
        if want != flags && libc::fcntl(fd, libc::F_SETFL, want) < 0 {
            bail!("fcntl(F_SETFL): {}", errno());
        }
    }
    Ok(())
}

pub(super) fn set_cloexec(fd: RawFd, on: bool) -> Result<()> {
    let flag = if on { libc::FD_CLOEXEC } else { 0 };
    // SAFETY: plain fcntl on a descriptor we own.
    if unsafe { libc::fcntl(fd, libc::F_SETFD, flag) } < 0 {
        bail!("fcntl(F_SETFD): {}", errno());
    }
    Ok(())
}

/// Socket and pipe descriptors of one side.
pub(super) struct Fds {
    pub(super) uds: OwnedFd,
    pub(super) udp: OwnedFd,
    pub(super) pipe_r: OwnedFd,
    pub(super) pipe_w: OwnedFd,
}

impl Fds {
    pub(super) fn raw(&self) -> [RawFd; 4] {
        [
            self.uds.as_raw_fd(),
            self.udp.as_raw_fd(),
            self.pipe_r.as_raw_fd(),
            self.pipe_w.as_raw_fd(),
        ]
    }
}

/// Creates both sides' descriptors, all close-on-exec.
pub(super) fn make_fds() -> Result<(Fds, Fds)> {
    let mut sv = [0 as RawFd; 2];
    // SAFETY: sv is valid for two descriptors.
    if unsafe {
        libc::socketpair(
            libc::AF_UNIX,
            libc::SOCK_SEQPACKET | libc::SOCK_CLOEXEC,
            0,
            sv.as_mut_ptr(),
        )
    } != 0
    {
        bail!("socketpair(AF_UNIX, SOCK_SEQPACKET): {}", errno());
    }
    // SAFETY: freshly created descriptors, owned from here on.
    let (uds_a, uds_b) = unsafe { (OwnedFd::from_raw_fd(sv[0]), OwnedFd::from_raw_fd(sv[1])) };

    let a = std::net::UdpSocket::bind("127.0.0.1:0").context("udp bind")?;
    let b = std::net::UdpSocket::bind("127.0.0.1:0").context("udp bind")?;
    a.connect(b.local_addr()?).context("udp connect")?;
    b.connect(a.local_addr()?).context("udp connect")?;

    let pipe = || -> Result<(OwnedFd, OwnedFd)> {
        let mut p = [0 as RawFd; 2];
        // SAFETY: p is valid for two descriptors.
        if unsafe { libc::pipe2(p.as_mut_ptr(), libc::O_CLOEXEC) } != 0 {
            bail!("pipe2: {}", errno());
        }
        // SAFETY: freshly created descriptors.
        Ok(unsafe { (OwnedFd::from_raw_fd(p[0]), OwnedFd::from_raw_fd(p[1])) })
    };
    let (ping_to_pong_r, ping_to_pong_w) = pipe()?;
    let (pong_to_ping_r, pong_to_ping_w) = pipe()?;
    Ok((
        Fds {
            uds: uds_a,
            udp: OwnedFd::from(a),
            pipe_r: pong_to_ping_r,
            pipe_w: ping_to_pong_w,
        },
        Fds {
            uds: uds_b,
            udp: OwnedFd::from(b),
            pipe_r: ping_to_pong_r,
            pipe_w: pong_to_ping_w,
        },
    ))
}
