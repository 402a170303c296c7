//! Progress while a pipeline runs: an overall bar, a bar per long-running node, and a
//! line for every node that ran or failed. Nothing is drawn when stderr is not a
//! terminal, with `--quiet`, or with `--json`.

use std::collections::HashMap;
use std::sync::Mutex;
use std::time::Duration;

use dragflow_engine::NodeError;
use dragflow_engine::record::{NodeRecord, Status};
use dragflow_engine::run::Observer;
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

/// The command-line observer.
pub struct CliObserver {
    multi: MultiProgress,
    total: ProgressBar,
    bars: Mutex<HashMap<String, ProgressBar>>,
    quiet: bool,
}

impl CliObserver {
    /// An observer for a run of `instances` instances.
    pub fn new(instances: usize, quiet: bool) -> CliObserver {
        let target = if quiet {
            ProgressDrawTarget::hidden()
        } else {
            ProgressDrawTarget::stderr()
        };
        let multi = MultiProgress::with_draw_target(target);
        let total = multi.add(ProgressBar::new(instances as u64));
        total.set_style(
            ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} nodes {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        total.enable_steady_tick(Duration::from_millis(200));
        CliObserver {
            multi,
            total,
            bars: Mutex::new(HashMap::new()),
            quiet,
        }
    }

    /// Removes the bars.
    pub fn finish(&self) {
        self.total.finish_and_clear();
        let _ = self.multi.clear();
    }

    fn line(&self, s: String) {
        if !self.quiet {
            // Printed above the bars (or plainly when there are none).
            if self.multi.is_hidden() {
                eprintln!("{s}");
            } else {
                let _ = self.multi.println(s);
            }
        }
    }
}

impl Observer for CliObserver {
    fn started(&self, id: &str) {
        self.total.set_message(id.to_string());
    }

    fn finished(&self, r: &NodeRecord, error: Option<&NodeError>) {
        self.total.inc(1);
        if let Ok(mut bars) = self.bars.lock()
            && let Some(b) = bars.remove(&r.id)
        {
            b.finish_and_clear();
        }
        match r.status {
            Status::Ran => self.line(format!(
                "  ran     {:<40} {:>8.2} s  {}",
                r.id, r.seconds, r.reason
            )),
            Status::Failed => {
                let mut s = format!("  FAILED  {}: {}", r.id, r.reason);
                if let Some(d) = error
                    .and_then(|e| e.details.as_ref())
                    .filter(|d| !d.is_empty())
                {
                    for l in d.lines() {
                        s.push_str("\n          | ");
                        s.push_str(l);
                    }
                }
                // Failures are shown even with --quiet.
                if self.quiet {
                    eprintln!("{s}")
                } else {
                    self.line(s)
                }
            }
            Status::Skipped if r.reason.starts_with("upstream") => {
                self.line(format!("  skipped {:<40} {}", r.id, r.reason))
            }
            _ => {}
        }
    }

    fn progress(&self, id: &str, done: u64, total: u64, what: &str) {
        let Ok(mut bars) = self.bars.lock() else {
            return;
        };
        let bar = bars.entry(id.to_string()).or_insert_with(|| {
            let b = self.multi.add(ProgressBar::new(total));
            b.set_style(
                ProgressStyle::with_template("  {prefix:<30} {bar:30} {pos}/{len} {msg} ({eta})")
                    .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            b.set_prefix(id.to_string());
            b
        });
        bar.set_length(total);
        bar.set_position(done);
        bar.set_message(what.to_string());
    }
}
