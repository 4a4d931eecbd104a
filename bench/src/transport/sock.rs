//! Mechanisms (c) and (d): a connected message socket, the `SOCK_SEQPACKET` Unix pair or
//! the connected UDP sockets on 127.0.0.1.

use std::os::fd::RawFd;

use anyhow::{bail, Result};

use super::endpoint::{check_deadline, get_seq, put_seq, Endpoint};
use super::fds::errno;

/// (c), (d) A connected message socket (SOCK_SEQPACKET Unix pair or connected UDP).
pub(super) struct SockEnd {
    fd: RawFd,
    busy: bool,
    buf: Vec<u8>,
    what: &'static str,
}

impl SockEnd {
    pub(super) fn new(fd: RawFd, size: usize, busy: bool, what: &'static str) -> SockEnd {
        let mut buf = vec![0xa5; size];
        put_seq(&mut buf, 0);
        SockEnd {
            fd,
            busy,
            buf,
            what,
        }
    }

    #[inline]
    fn send_buf(&mut self) -> Result<()> {
        loop {
            // SAFETY: buf is valid for buf.len() bytes of reads.
            let n = unsafe { libc::send(self.fd, self.buf.as_ptr().cast(), self.buf.len(), 0) };
            if n == self.buf.len() as isize {
                return Ok(());
            }
            let e = errno();
            if n < 0 && e.kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            bail!("{} send returned {n}: {e}", self.what);
        }
    }

    #[inline]
    fn recv_buf(&mut self, deadline_ns: u64) -> Result<()> {
        let flags = if self.busy { libc::MSG_DONTWAIT } else { 0 };
        let mut spins = 0u32;
        loop {
            // SAFETY: buf is valid for buf.len() bytes of writes.
            let n =
                unsafe { libc::recv(self.fd, self.buf.as_mut_ptr().cast(), self.buf.len(), flags) };
            if n == self.buf.len() as isize {
                return Ok(());
            }
            if n < 0 {
                let e = errno();
                match e.raw_os_error() {
                    Some(libc::EAGAIN) | Some(libc::EINTR) => {
                        check_deadline(&mut spins, deadline_ns, self.what)?;
                        continue;
                    }
                    _ => bail!("{} recv: {e}", self.what),
                }
            }
            bail!(
                "{} recv returned {n} bytes, not {} (peer gone?)",
                self.what,
                self.buf.len()
            );
        }
    }
}

impl Endpoint for SockEnd {
    #[inline]
    fn send(&mut self, seq: u64) -> Result<()> {
        put_seq(&mut self.buf, seq);
        self.send_buf()
    }

    #[inline]
    fn recv(&mut self, expect: u64, deadline_ns: u64) -> Result<()> {
        self.recv_buf(deadline_ns)?;
        let got = get_seq(&self.buf);
        if got != expect {
            bail!("{}: got seq {got}, expected {expect}", self.what);
        }
        Ok(())
    }

    #[inline]
    fn echo(&mut self, deadline_ns: u64) -> Result<()> {
        self.recv_buf(deadline_ns)?;
        self.send_buf()
    }
}
