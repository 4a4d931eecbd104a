//! Mechanism (e): a pipe each way.

use std::os::fd::RawFd;

use anyhow::{bail, Result};

use super::endpoint::{check_deadline, get_seq, put_seq, Endpoint};
use super::fds::{errno, set_nonblocking};

/// (e) One pipe each way.
pub(super) struct PipeEnd {
    rfd: RawFd,
    wfd: RawFd,
    busy: bool,
    buf: Vec<u8>,
}

impl PipeEnd {
    pub(super) fn new(rfd: RawFd, wfd: RawFd, size: usize, busy: bool) -> PipeEnd {
        PipeEnd {
            rfd,
            wfd,
            busy,
            buf: vec![0xa5; size],
        }
    }

    #[inline]
    fn write_buf(&mut self) -> Result<()> {
        let mut done = 0;
        while done < self.buf.len() {
            // SAFETY: the range is inside buf.
            let n = unsafe {
                libc::write(
                    self.wfd,
                    self.buf[done..].as_ptr().cast(),
                    self.buf.len() - done,
                )
            };
            if n > 0 {
                done += n as usize;
            } else if n < 0 && errno().kind() == std::io::ErrorKind::Interrupted {
                continue;
            } else {
                bail!("pipe write returned {n}: {}", errno());
            }
        }
        Ok(())
    }

    #[inline]
    fn read_buf(&mut self, deadline_ns: u64) -> Result<()> {
        let mut done = 0;
        let mut spins = 0u32;
        while done < self.buf.len() {
            // SAFETY: the range is inside buf.
            let n = unsafe {
                libc::read(
                    self.rfd,
                    self.buf[done..].as_mut_ptr().cast(),
                    self.buf.len() - done,
                )
            };
            if n > 0 {
                done += n as usize;
            } else if n == 0 {
                bail!("pipe closed by the peer");
            } else {
                let e = errno();
                match e.raw_os_error() {
                    Some(libc::EAGAIN) | Some(libc::EINTR) => {
                        check_deadline(&mut spins, deadline_ns, "pipe")?
                    }
                    _ => bail!("pipe read: {e}"),
                }
            }
        }
        Ok(())
    }
}

impl Endpoint for PipeEnd {
    fn begin(&mut self) -> Result<()> {
        set_nonblocking(self.rfd, self.busy)
    }

    #[inline]
    fn send(&mut self, seq: u64) -> Result<()> {
        put_seq(&mut self.buf, seq);
        self.write_buf()
    }

    #[inline]
    fn recv(&mut self, expect: u64, deadline_ns: u64) -> Result<()> {
        self.read_buf(deadline_ns)?;
        let got = get_seq(&self.buf);
        if got != expect {
            bail!("pipe: got seq {got}, expected {expect}");
        }
        Ok(())
    }

    #[inline]
    fn echo(&mut self, deadline_ns: u64) -> Result<()> {
        self.read_buf(deadline_ns)?;
        self.write_buf()
    }
}
