//! The per-part verdict of a multi-host run ([`crate::app::App::judge_parts`]): each part
//! of the controlled system (the paper: each vessel) is judged on its own, and a part one
//! of whose tasks ran on a lost host is named lost instead of judged. So a vessel host
//! that dies loses its vessel, and the other vessels keep a verdict of their own.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::app::{App, TaskResult};
use crate::graph::Graph;
use crate::launch::read_results;

use super::HostsPlan;

/// One part's row of the hosts report (`parts[]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartRow {
    /// The part (e.g. `vessel 2`).
    pub name: String,
    /// The hosts its own tasks ran on.
    pub hosts: Vec<String>,
    /// One of those hosts was lost: the part is not judged.
    pub lost: bool,
    /// The application's figure (the paper: its worst true max |z|/bound), if any.
    pub ratio: Option<f64>,
    /// `held`, `violated`, or `lost`.
    pub verdict: String,
}

/// Every task's result in graph order, read from the folder of the host it ran on
/// (`None` where that host wrote nothing).
pub fn results_by_host(placed: &Graph, plan: &HostsPlan, out: &Path) -> Vec<Option<TaskResult>> {
    let mut results: Vec<Option<TaskResult>> = vec![None; placed.len()];
    for h in &plan.hosts {
        let dir = out.join("hosts").join(&h.name);
        for (name, r) in h.tasks.iter().zip(read_results(&dir, &h.tasks)) {
            if let Some(i) = placed.find(name) {
                results[i] = r;
            }
        }
    }
    results
}

/// The application's parts of a run, each judged or named lost (`lost_hosts`).
pub fn judge<A: App>(
    cfg: &A::Config,
    placed: &Graph,
    results: &[Option<TaskResult>],
    lost_hosts: &[String],
) -> Vec<PartRow> {
    let names: Vec<String> = placed.spec.tasks.iter().map(|t| t.name.clone()).collect();
    A::judge_parts(cfg, &names, results)
        .into_iter()
        .map(|p| {
            let mut hosts: Vec<String> = Vec::new();
            for t in &p.tasks {
                if let Some(i) = placed.find(t) {
                    let h = &placed.spec.tasks[i].host;
                    if !hosts.contains(h) {
                        hosts.push(h.clone());
                    }
                }
            }
            let lost = hosts.iter().any(|h| lost_hosts.contains(h));
            let verdict = match (lost, p.held) {
                (true, _) => "lost",
                (false, true) => "held",
                (false, false) => "violated",
            };
            PartRow {
                name: p.name,
                hosts,
                lost,
                ratio: p.ratio,
                verdict: verdict.into(),
            }
        })
        .collect()
}

/// Whether every part that was not lost held (`None`: no part was judged).
pub fn held(parts: &[PartRow]) -> Option<bool> {
    let judged: Vec<&PartRow> = parts.iter().filter(|p| !p.lost).collect();
    (!judged.is_empty()).then(|| judged.iter().all(|p| p.verdict == "held"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(name: &str, lost: bool, verdict: &str) -> PartRow {
        PartRow {
            name: name.into(),
            hosts: vec![format!("h-{name}")],
            lost,
            ratio: None,
            verdict: verdict.into(),
        }
    }

    #[test]
    fn a_lost_part_is_left_out_of_the_verdict_and_a_violated_one_is_not() {
        let mut v = vec![
            row("a", false, "held"),
            row("b", true, "lost"),
            row("c", false, "held"),
        ];
        assert_eq!(held(&v), Some(true));
        v[2].verdict = "violated".into();
        assert_eq!(held(&v), Some(false));
        assert_eq!(held(&[row("b", true, "lost")]), None);
        assert_eq!(held(&[]), None);
    }
}
