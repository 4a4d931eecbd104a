//! A ring member process (the hidden `wake-ring-peer` subcommand): follows the control
//! lines of the bench process, segment by segment.

use std::fs::File;
use std::io::{BufRead, BufReader, Write};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};

use anyhow::{bail, Context, Result};
use flotilla_runtime::{apply_rt, RtRequest, RunId};

use super::ports::Ports;
use super::touch::Touch;
use super::{RingPeerArgs, WakeKind};

fn one_line(e: &anyhow::Error) -> String {
    format!("{e:#}").replace('\n', " ")
}

fn reply(line: &str) -> Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(line.as_bytes())?;
    out.write_all(b"\n")?;
    out.flush()?;
    Ok(())
}

/// Entry point of the hidden `wake-ring-peer` subcommand: ring member `--index`.
pub fn peer(a: RingPeerArgs) -> Result<()> {
    let res = peer_session(&a);
    if let Err(e) = &res {
        // The bench reads this line; if it is gone too, stderr still tells.
        let _ = reply(&format!("E {}", one_line(e)));
    }
    res
}

fn peer_session(a: &RingPeerArgs) -> Result<()> {
    // SAFETY: F_GETFD only checks that the descriptor exists.
    if a.ctl_fd < 0 || unsafe { libc::fcntl(a.ctl_fd, libc::F_GETFD) } < 0 {
        bail!("control descriptor {} not inherited", a.ctl_fd);
    }
    // SAFETY: the descriptor was inherited for exactly this use and nothing else owns it.
    let ctl = unsafe { OwnedFd::from_raw_fd(a.ctl_fd) };
    set_cloexec(ctl.as_raw_fd(), true)?;
    let mut ctl = BufReader::new(File::from(ctl));
    let rt = apply_rt(&RtRequest {
        cpu: Some(a.cpu),
        priority: (a.priority > 0).then_some(a.priority),
        mlockall: true,
        timer_slack_ns: Some(1),
    });
    let run = RunId::from_parts(a.prefix.clone(), a.root.clone());
    let mut touch = Touch::new(a.touch);
    reply(&format!("HELLO {}", serde_json::to_string(&rt)?))?;
    let mut ports: Option<Ports> = None;
    let mut line = String::new();
    loop {
        line.clear();
        if ctl.read_line(&mut line)? == 0 {
            bail!("the bench process closed the control pipe");
        }
        let mut it = line.split_whitespace();
        match it.next() {
            Some("L") => {
                let kind = WakeKind::parse(it.next().context("L without a kind")?)?;
                let seg: usize = it
                    .next()
                    .and_then(|s| s.parse().ok())
                    .context("L without a segment number")?;
                // The previous segment's ports (if any) go first.
                drop(ports.take());
                ports = Some(Ports::listen(&run, kind, seg, a.index, a.procs)?);
                reply("LISTENING")?;
            }
            Some("C") => {
                ports.as_mut().context("C before L")?.connect()?;
                reply("READY")?;
            }
            Some("G") => {
                let p = ports.take().context("G before L")?;
                for r in 0..a.warmup + a.rounds {
                    p.wait(r, &|| None)?;
                    touch.hop(r);
                    p.notify()?;
                }
                drop(p);
                reply("DONE")?;
            }
            Some("Q") => return Ok(()),
            other => bail!("unexpected control line {other:?}"),
        }
    }
}

pub(super) fn set_cloexec(fd: RawFd, on: bool) -> Result<()> {
    let flag = if on { libc::FD_CLOEXEC } else { 0 };
    // SAFETY: plain fcntl on a descriptor we own.
    if unsafe { libc::fcntl(fd, libc::F_SETFD, flag) } < 0 {
        bail!("fcntl(F_SETFD): {}", std::io::Error::last_os_error());
    }
    Ok(())
}
