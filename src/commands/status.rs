//! `hydra status`: every cell's daemon state, result age and last check, over zenoh.
//!
//! Each daemon answers on `hydra/<cell>/status` (`[daemon] status_key`); this asks
//! `hydra/*/status`, or the keys of the cells named with `--cell` (a cell behind
//! `[daemon.operators]` refuses a wildcard query by its access policy: name it).

use std::time::Duration;

use drivers::msg::Time;
use drivers::ros_zenoh::{Node, ZenohSettings};

use crate::commands::{runtime, Common};
use crate::daemon::Status;
use crate::error::HydraError;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub common: Common,
    /// Only these cells (`hydra/<cell>/status`); else every cell that answers.
    #[arg(long = "cell")]
    pub cells: Vec<String>,
    /// How long to wait for answers (s).
    #[arg(long, default_value_t = 2.0)]
    pub timeout: f64,
    /// Print the statuses as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// A status larger than this is not one (a daemon's is a few hundred bytes).
const MAX_STATUS: usize = 1 << 20;

/// One cell's answer.
#[derive(Debug)]
pub struct CellStatus {
    pub key: String,
    pub status: Result<Status, String>,
}

/// Asks `keys` (wildcards allowed); every answer, by key, and what could not be read.
pub async fn query(
    settings: &ZenohSettings,
    keys: &[String],
    timeout: Duration,
) -> Result<Vec<CellStatus>, HydraError> {
    let node = Node::open(settings, "hydra_status").await?;
    let mut out = Vec::new();
    for key in keys {
        let (replies, errors) = node.get_key_all(key, timeout, MAX_STATUS).await?;
        for (k, bytes) in replies {
            let status = serde_json::from_slice::<Status>(&bytes)
                .map_err(|e| format!("not a Hydra status: {e}"));
            out.push(CellStatus { key: k, status });
        }
        for e in errors {
            out.push(CellStatus {
                key: key.clone(),
                status: Err(e),
            });
        }
    }
    out.sort_by(|a, b| a.key.cmp(&b.key));
    out.dedup_by(|a, b| a.key == b.key && a.status.is_ok() && b.status.is_ok());
    Ok(out)
}

/// `3 d`, `5 h`, `12 min`, `40 s` since `t` (s since the epoch); `-` when unknown.
pub fn age(t: Option<f64>, now: f64) -> String {
    let Some(t) = t.filter(|t| t.is_finite()) else {
        return "-".into();
    };
    let s = (now - t).max(0.0);
    if s >= 86_400.0 {
        format!("{:.0} d", s / 86_400.0)
    } else if s >= 3_600.0 {
        format!("{:.0} h", s / 3_600.0)
    } else if s >= 60.0 {
        format!("{:.0} min", s / 60.0)
    } else {
        format!("{s:.0} s")
    }
}

/// The table `hydra status` prints.
pub fn table(cells: &[CellStatus], now: f64) -> String {
    let mut rows = vec![[
        "cell".to_string(),
        "state".into(),
        "result age".into(),
        "last check".into(),
        "drift mm".into(),
        "message".into(),
    ]];
    for c in cells {
        rows.push(match &c.status {
            Ok(s) => [
                if s.cell.is_empty() {
                    c.key.clone()
                } else {
                    s.cell.clone()
                },
                s.state.to_string(),
                age(s.result_written, now),
                age(s.checked_at, now),
                s.last_robot_check
                    .as_ref()
                    .map(|d| d.shown())
                    .unwrap_or_else(|| "-".into()),
                s.message.clone(),
            ],
            Err(e) => [
                c.key.clone(),
                "unreadable".into(),
                "-".into(),
                "-".into(),
                "-".into(),
                e.clone(),
            ],
        });
    }
    let width: Vec<usize> = (0..6)
        .map(|i| rows.iter().map(|r| r[i].chars().count()).max().unwrap_or(0))
        .collect();
    rows.iter()
        .map(|r| {
            let line: Vec<String> = r
                .iter()
                .zip(&width)
                .map(|(v, w)| format!("{v:<w$}"))
                .collect();
            line.join("  ").trim_end().to_string() + "\n"
        })
        .collect()
}

pub fn run(a: Args) -> Result<(), HydraError> {
    let cfg = a.common.load()?;
    if !(a.timeout > 0.0 && a.timeout <= 60.0) {
        return Err(HydraError::Cell(format!(
            "--timeout {} s: between 0 and 60 s",
            a.timeout
        )));
    }
    let keys: Vec<String> = if a.cells.is_empty() {
        vec!["hydra/*/status".into()]
    } else {
        a.cells
            .iter()
            .map(|c| {
                if c.is_empty() || c.contains(['/', '*', '$', '#', '?']) {
                    Err(HydraError::Cell(format!(
                        "--cell `{c}`: a cell name, not a key expression"
                    )))
                } else {
                    Ok(format!("hydra/{c}/status"))
                }
            })
            .collect::<Result<_, _>>()?
    };
    let cells =
        runtime()?.block_on(query(&cfg.zenoh, &keys, Duration::from_secs_f64(a.timeout)))?;
    if cells.is_empty() {
        return Err(HydraError::Cell(format!(
            "no cell answered on {} within {} s",
            keys.join(", "),
            a.timeout
        )));
    }
    if a.json {
        let v: Vec<serde_json::Value> = cells
            .iter()
            .map(|c| match &c.status {
                Ok(s) => serde_json::json!({"key": c.key, "status": s}),
                Err(e) => serde_json::json!({"key": c.key, "error": e}),
            })
            .collect();
        println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
    } else {
        print!("{}", table(&cells, Time::now().as_secs_f64()));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ages_and_the_table() {
        assert_eq!(age(None, 10.0), "-");
        assert_eq!(age(Some(f64::NAN), 10.0), "-");
        assert_eq!(age(Some(0.0), 40.0), "40 s");
        assert_eq!(age(Some(0.0), 720.0), "12 min");
        assert_eq!(age(Some(0.0), 3.0 * 86_400.0), "3 d");
        assert_eq!(age(Some(100.0), 10.0), "0 s");
        let s = Status {
            cell: "cell-a".into(),
            message: "published".into(),
            result_written: Some(0.0),
            ..Default::default()
        };
        let t = table(
            &[
                CellStatus {
                    key: "hydra/cell-a/status".into(),
                    status: Ok(s),
                },
                CellStatus {
                    key: "hydra/b/status".into(),
                    status: Err("not a Hydra status".into()),
                },
            ],
            7_200.0,
        );
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 3, "{t}");
        assert!(
            lines[1].starts_with("cell-a") && lines[1].contains("2 h"),
            "{t}"
        );
        assert!(lines[2].contains("unreadable"), "{t}");
        // A check too few points matched says nothing: no figure is shown for it.
        let check = |conclusive| {
            let s = Status {
                cell: "c".into(),
                last_robot_check: Some(crate::daemon::drift::DriftCheck {
                    displacement_mm: 25.31,
                    matched: 51,
                    considered: 1060,
                    conclusive,
                    ..Default::default()
                }),
                ..Default::default()
            };
            let c = CellStatus {
                key: "k".into(),
                status: Ok(s.clone()),
            };
            let d = s.diagnostics();
            let v = |k: &str| {
                d.status[0]
                    .values
                    .iter()
                    .find(|kv| kv.key == k)
                    .map(|kv| kv.value.clone())
            };
            (table(&[c], 0.0), v("drift_mm"), v("drift_matched"))
        };
        let (t, mm, of) = check(false);
        assert!(t.contains("inconclusive") && !t.contains("25.3"), "{t}");
        assert_eq!(mm.as_deref(), Some("inconclusive"));
        assert_eq!(of.as_deref(), Some("51 of 1060"));
        let (t, mm, _) = check(true);
        assert!(t.contains("25.310"), "{t}");
        assert_eq!(mm.as_deref(), Some("25.310"));
    }
}
