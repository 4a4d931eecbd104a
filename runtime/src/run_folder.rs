//! Names of run folders: `runs/<local time>-<kind>/`, e.g.
//! `runs/2026-12-17T05-49-23-launch/`, readable and sorted by start time; a second run of
//! the same kind started in the same second gets `-2`, a third `-3`, and so on.
//!
//! Folders named by the releases before (`runs/<kind>-<unix seconds>-<pid>/`) are still
//! recognised by [`parse_name`]: every reader of a run folder (replay, plots, `runs`)
//! takes a path and looks at what is inside, so the name only tells a person (and
//! `flotilla runs`) the kind and the start.

use std::path::{Path, PathBuf};

use chrono::{DateTime, Local, NaiveDateTime, TimeZone};

/// The folder new runs go to when no `--out` is given (relative to the working folder).
pub const DEFAULT_RUNS: &str = "runs";

/// The time format of a run folder's name (local time, no `:`, which some file systems
/// and tools refuse).
pub const TIME_FORMAT: &str = "%Y-%m-%dT%H-%M-%S";

/// Most suffixes tried for runs of one kind started in the same second.
const MAX_SUFFIX: u32 = 1000;

/// The name of a run folder of `kind` started at `t`, with the `n`-th suffix (`n` < 2:
/// none).
pub fn folder_name(t: &DateTime<Local>, kind: &str, n: u32) -> String {
    let stamp = t.format(TIME_FORMAT);
    if n < 2 {
        format!("{stamp}-{kind}")
    } else {
        format!("{stamp}-{kind}-{n}")
    }
}

/// Creates (and so claims: `mkdir` is atomic, two processes never get the same one) a
/// new run folder of `kind` in `base`, named by the local time now, with the first free
/// suffix. `base` is created if missing.
pub fn create(base: &Path, kind: &str) -> std::io::Result<PathBuf> {
    create_at(base, kind, &Local::now())
}

/// [`create`] at the time `t`.
pub fn create_at(base: &Path, kind: &str, t: &DateTime<Local>) -> std::io::Result<PathBuf> {
    std::fs::create_dir_all(base)?;
    for n in 1..=MAX_SUFFIX {
        let dir = base.join(folder_name(t, kind, n));
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
    Err(std::io::Error::new(
        std::io::ErrorKind::AlreadyExists,
        format!(
            "{} runs of kind {kind} started in the second {} in {}",
            MAX_SUFFIX,
            t.format(TIME_FORMAT),
            base.display()
        ),
    ))
}

/// What a run folder's name says: its kind and start time.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NameInfo {
    /// The kind (`launch`, `soak`, `sim`, `sweep`, `compare`, or an application's
    /// `<name>-<mode>`).
    pub kind: String,
    /// When the run started (local time), to the second.
    pub started: DateTime<Local>,
    /// The name has the old form, `<kind>-<unix seconds>-<pid>`.
    pub legacy: bool,
}

/// Reads a run folder's name, of the new form (`2026-12-17T05-49-23-launch`, with an
/// optional `-<n>` suffix) or the old one (`launch-1781234567-4242`); `None` for any other
/// name.
pub fn parse_name(name: &str) -> Option<NameInfo> {
    // New: a fixed-width time stamp, a dash, the kind.
    if name.len() > 20 && name.is_char_boundary(19) && name.as_bytes()[19] == b'-' {
        if let Ok(t) = NaiveDateTime::parse_from_str(&name[..19], TIME_FORMAT) {
            let mut kind = &name[20..];
            if let Some((k, n)) = kind.rsplit_once('-') {
                if !k.is_empty() && n.parse::<u32>().is_ok_and(|n| n >= 2) {
                    kind = k;
                }
            }
            let started = Local.from_local_datetime(&t).earliest()?;
            return (!kind.is_empty()).then(|| NameInfo {
                kind: kind.to_string(),
                started,
                legacy: false,
            });
        }
    }
    // Old: `<kind>-<unix seconds>-<pid>`.
    let (rest, pid) = name.rsplit_once('-')?;
    let (kind, secs) = rest.rsplit_once('-')?;
    pid.parse::<u32>().ok()?;
    let secs: i64 = secs.parse().ok()?;
    // A kind is a word (an application's may hold dashes), never a time stamp.
    let word = |k: &str| {
        k.starts_with(|c: char| c.is_ascii_alphabetic())
            && k.chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    };
    if !word(kind) {
        return None;
    }
    let started = Local.timestamp_opt(secs, 0).single()?;
    Some(NameInfo {
        kind: kind.to_string(),
        started,
        legacy: true,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_readable_unique_and_parse_back() {
        let base = std::env::temp_dir().join(format!("flotilla-unit-rf-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        let t = Local.with_ymd_and_hms(2026, 12, 17, 5, 49, 23).unwrap();
        let a = create_at(&base, "launch", &t).unwrap();
        let b = create_at(&base, "launch", &t).unwrap();
        let c = create_at(&base, "sim", &t).unwrap();
        let name = |p: &Path| p.file_name().unwrap().to_str().unwrap().to_string();
        assert_eq!(name(&a), "2026-12-17T05-49-23-launch");
        assert_eq!(name(&b), "2026-12-17T05-49-23-launch-2");
        assert_eq!(name(&c), "2026-12-17T05-49-23-sim");
        for (p, kind) in [(&a, "launch"), (&b, "launch"), (&c, "sim")] {
            let i = parse_name(&name(p)).unwrap();
            assert_eq!(i.kind, kind);
            assert_eq!(i.started, t);
            assert!(!i.legacy);
        }
        // An application's kind holds dashes.
        let i = parse_name("2026-12-17T05-49-23-servo-realtime").unwrap();
        assert_eq!(i.kind, "servo-realtime");
        std::fs::remove_dir_all(&base).unwrap();
    }

    #[test]
    fn old_names_still_parse_and_others_do_not() {
        let i = parse_name("launch-1781234567-4242").unwrap();
        assert_eq!(i.kind, "launch");
        assert_eq!(i.started.timestamp(), 1_781_234_567);
        assert!(i.legacy);
        let i = parse_name("servo-lockstep-1781234567-4242").unwrap();
        assert_eq!(i.kind, "servo-lockstep");
        for bad in [
            "",
            "run",
            "my-run",
            "2026-12-17T05-49-23",
            "2026-13-40T05-49-23-x",
        ] {
            assert_eq!(parse_name(bad), None, "{bad}");
        }
    }
}
