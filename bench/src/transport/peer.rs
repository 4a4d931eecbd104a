//! The pong process (the hidden `transport-peer` subcommand): opens its side, then echoes
//! each batch the ping side starts over the control channel.

use std::io::{BufRead, Write};
use std::os::fd::{FromRawFd, OwnedFd, RawFd};

use anyhow::{anyhow, bail, Context, Result};
use flotilla_runtime::{apply_rt, RtRequest, RunId};

use super::fds::{errno, set_cloexec, Fds};
use super::side::{open_side, Role};
use super::{combos, PeerArgs};

/// Entry point of the hidden `transport-peer` subcommand: the pong side.
pub fn peer(a: PeerArgs) -> Result<()> {
    // Die with the ping side, whatever happens to it.
    // SAFETY: plain prctl/getppid calls.
    unsafe {
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
        if libc::getppid() as u32 != a.parent_pid {
            bail!("the ping process is already gone");
        }
    }
    let [uds, udp, pipe_r, pipe_w] = <[RawFd; 4]>::try_from(a.fds.as_slice())
        .map_err(|_| anyhow!("expected 4 descriptors, got {:?}", a.fds))?;
    for fd in [uds, udp, pipe_r, pipe_w] {
        // SAFETY: F_GETFD only checks that the descriptor exists.
        if unsafe { libc::fcntl(fd, libc::F_GETFD) } < 0 {
            bail!("descriptor {fd} not inherited: {}", errno());
        }
        set_cloexec(fd, true)?;
    }
    // SAFETY: the descriptors were inherited for exactly this use and nothing else owns them.
    let fds = unsafe {
        Fds {
            uds: OwnedFd::from_raw_fd(uds),
            udp: OwnedFd::from_raw_fd(udp),
            pipe_r: OwnedFd::from_raw_fd(pipe_r),
            pipe_w: OwnedFd::from_raw_fd(pipe_w),
        }
    };
    let rt = apply_rt(&RtRequest {
        cpu: Some(a.cpu),
        priority: (a.priority > 0).then_some(a.priority),
        mlockall: true,
        timer_slack_ns: Some(1),
    });
    let run = RunId::from_parts(a.prefix, a.root);
    let list = combos(&a.transports, &a.payloads, &a.modes);
    let mut out = std::io::stdout().lock();
    let reply = |out: &mut std::io::StdoutLock<'_>, line: &str| -> Result<()> {
        out.write_all(line.as_bytes())?;
        out.flush()?;
        Ok(())
    };
    let mut side = match open_side(&run, Role::Pong, &list, fds) {
        Ok(s) => s,
        Err(e) => {
            reply(&mut out, &format!("E {}\n", one_line(&e)))?;
            return Err(e);
        }
    };
    reply(
        &mut out,
        &format!("READY {}\n", serde_json::to_string(&rt)?),
    )?;
    for line in std::io::stdin().lock().lines() {
        let line = line?;
        let mut it = line.split_whitespace();
        match it.next() {
            Some("B") => {
                let idx: usize = it
                    .next()
                    .and_then(|s| s.parse().ok())
                    .context("batch index")?;
                let n: usize = it
                    .next()
                    .and_then(|s| s.parse().ok())
                    .context("batch size")?;
                let end = side.ends.get_mut(idx).context("batch index out of range")?;
                match end.pong(n) {
                    Ok(()) => reply(&mut out, "D\n")?,
                    Err(e) => {
                        reply(&mut out, &format!("E {}\n", one_line(&e)))?;
                        return Err(e);
                    }
                }
            }
            Some("Q") => break,
            other => bail!("unexpected control line {other:?}"),
        }
    }
    drop(side);
    Ok(())
}

fn one_line(e: &anyhow::Error) -> String {
    format!("{e:#}").replace('\n', " ")
}
