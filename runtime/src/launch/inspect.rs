//! iceoryx2's own tools on a live graph: every launch writes its iceoryx2 configuration
//! (the run's `global.prefix` and `root-path`, iceoryx2's defaults otherwise: what every
//! task process of the run builds, [`crate::transport::iceoryx2_config`]) to
//! `<out>/config/iceoryx2.toml`, readable by the run's owner only (mode 0600).
//!
//! That place is iceoryx2's own: its command-line tools (`iox2`, crate `iceoryx2-cli`)
//! read no environment variable and take no `--config` option, they load the global
//! configuration from `config/iceoryx2.toml` below the working folder first (then the
//! user's and the system's). So, while the run goes,
//!
//! ```text
//! cd <out> && iox2 service list
//! ```
//!
//! lists the run's services, and `iox2 service details plant`, `iox2 node list` work the
//! same way. The file stays after the run (its prefix is the report's `run.prefix`); the
//! run's shared memory and root folder are gone then, so the tools find nothing.

use std::io::Write;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

use super::LaunchError;
use crate::run::RunId;

/// Where, below a run folder, the iceoryx2 configuration goes (iceoryx2's project-local
/// configuration file, relative to the working folder of its tools).
pub const IOX2_CONFIG_FILE: &str = "config/iceoryx2.toml";

/// Writes `<out>/config/iceoryx2.toml` for `run` (mode 0600, replacing an earlier one)
/// and returns its path.
pub fn write_iceoryx2_config(out: &Path, run: &RunId) -> Result<PathBuf, LaunchError> {
    let path = out.join(IOX2_CONFIG_FILE);
    let format = |msg: String| LaunchError::Format {
        path: path.clone(),
        msg,
    };
    let config = crate::transport::iceoryx2_config(run).map_err(|e| format(e.to_string()))?;
    let body = toml::to_string(&config).map_err(|e| {
        format(format!(
            "the iceoryx2 configuration does not serialize: {e}"
        ))
    })?;
    let text = format!(
        "# iceoryx2 configuration of the Flotilla run in this folder (prefix {}).\n\
         # While the run goes: cd into this run folder, then `iox2 service list`.\n\n{body}",
        run.prefix
    );
    let io = |source| LaunchError::Io {
        what: "cannot write",
        path: path.clone(),
        source,
    };
    let dir = path.parent().expect("has a parent");
    std::fs::create_dir_all(dir).map_err(io)?;
    // A new file each time, created 0600: an earlier one (or anything planted at the
    // name) is removed first, never written through.
    let _ = std::fs::remove_file(&path);
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(&path)
        .map_err(io)?;
    f.write_all(text.as_bytes()).map_err(io)?;
    Ok(path)
}

/// The one command that inspects the live graph of a run in `out` with `iox2`.
pub fn inspect_command(out: &Path) -> String {
    let dir = out.display().to_string();
    let quoted = if dir
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || "/._-+:,@".contains(c))
    {
        dir
    } else {
        format!("'{}'", dir.replace('\'', r"'\''"))
    };
    format!("cd {quoted} && iox2 service list")
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn the_file_is_private_and_iceoryx2_reads_the_runs_prefix_and_root() {
        let out = std::env::temp_dir().join(format!("flotilla-unit-iox2-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        let run = RunId::new_unique("unitiox");
        let p = write_iceoryx2_config(&out, &run).unwrap();
        // Twice: the second replaces the first.
        let p = write_iceoryx2_config(&out, &run)
            .map(|q| (q == p).then_some(q))
            .unwrap();
        let p = p.expect("the same path");
        let mode = std::fs::metadata(&p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600);
        // iceoryx2's own loader, as its tools call it.
        use iceoryx2::prelude::SemanticString;
        let fp = iceoryx2::prelude::FilePath::new(p.to_str().unwrap().as_bytes()).unwrap();
        let c = iceoryx2::config::Config::from_file(&fp).unwrap();
        assert_eq!(c.global.prefix.to_string(), run.prefix);
        assert_eq!(
            c.global.root_path().to_string().trim_end_matches('/'),
            run.root.to_str().unwrap()
        );
        assert_eq!(c, crate::transport::iceoryx2_config(&run).unwrap());
        assert_eq!(
            inspect_command(Path::new("runs/2026-12-17T05-49-23-launch")),
            "cd runs/2026-12-17T05-49-23-launch && iox2 service list"
        );
        assert_eq!(
            inspect_command(Path::new("/a b")),
            "cd '/a b' && iox2 service list"
        );
        std::fs::remove_dir_all(&out).unwrap();
    }
}
