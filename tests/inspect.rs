//! iceoryx2's own tools on a live graph: a launch writes `<out>/config/iceoryx2.toml`
//! (mode 0600), where iceoryx2's tools look for their configuration, holding the run's
//! prefix and root; with it, iceoryx2's own loader and service listing (what `iox2
//! service list` calls) find the services of the running graph. When an `iox2` binary is
//! at hand (`$IOX2`, or on PATH: `cargo install iceoryx2-cli --version 0.10.0`), it is
//! run too, from the run folder, as the launch tells a person to.

mod common;

use std::os::unix::fs::PermissionsExt;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use common::*;
use iceoryx2::prelude::*;

fn iox2() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("IOX2").filter(|p| !p.is_empty()) {
        return Some(PathBuf::from(p));
    }
    std::env::split_paths(&std::env::var_os("PATH")?)
        .map(|d| d.join("iox2"))
        .find(|p| p.is_file())
}

#[test]
fn iceoryx2_tools_list_the_services_of_a_running_launch() {
    let _graph = graph_slot();
    let d = TmpDir::new("inspect");
    let run = d.path().join("run");
    let l = Launch::start(&["launch", "--duration", "4"], &run);
    let file = run.join("config/iceoryx2.toml");
    // The services appear as the tasks come up: poll until these are listed.
    let wanted = ["plant", "sensor", "command/0", "disturbance/0"];
    let t0 = Instant::now();
    let mut names = Vec::new();
    while t0.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(100));
        let Some(fp) = file.to_str().and_then(|f| FilePath::new(f.as_bytes()).ok()) else {
            continue;
        };
        let Ok(config) = Config::from_file(&fp) else {
            continue;
        };
        names.clear();
        let listed = ipc::Service::list(&config, |s| {
            names.push(s.static_details.name().to_string());
            CallbackProgression::Continue
        });
        if listed.is_ok() && wanted.iter().all(|w| names.iter().any(|n| n == w)) {
            break;
        }
    }
    for s in wanted {
        assert!(names.iter().any(|n| n == s), "{s} not in {names:?}");
    }
    let mode = std::fs::metadata(&file).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o600);
    let iox2_listed = iox2().map(|iox2| {
        let o = std::process::Command::new(iox2)
            .args(["service", "list"])
            .current_dir(&run)
            .output()
            .expect("iox2 runs");
        let text = String::from_utf8_lossy(&o.stdout).into_owned();
        assert!(
            o.status.success(),
            "{text}{}",
            String::from_utf8_lossy(&o.stderr)
        );
        text
    });
    let out = l.wait(Duration::from_secs(60));
    let r = report_of_success(&out, &run);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(&format!(
            "inspect the live graph: cd {} && iox2 service list",
            run.display()
        )),
        "{stderr}"
    );
    // The file names the run of the report.
    let text = std::fs::read_to_string(&file).unwrap();
    assert!(
        text.contains(&format!("prefix = \"{}\"", r.run.prefix)),
        "{text}"
    );
    assert!(
        text.contains(&format!("root-path = \"{}/\"", r.run.root)),
        "{text}"
    );
    if let Some(listed) = iox2_listed {
        for s in ["plant", "sensor", "command/0"] {
            assert!(
                listed.contains(&format!("PublishSubscribe(\"{s}\")")),
                "{listed}"
            );
        }
    }
    assert_clean(&r);
}
