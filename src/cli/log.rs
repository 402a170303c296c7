//! `dragflow log`: the recorded runs of a pipeline (its run records in the cache), one
//! line each: number (for `diff PIPELINE@N` and `why --run N`), start time (UTC),
//! command, pipeline hash, instances ran/cached/failed/skipped, wall time.

use std::path::Path;

use dragflow_engine::record::Status;
use serde::Serialize;

use super::diff::runs_of;
use super::{CliError, CmdResult, Ctx, cache_dir};

/// `YYYY-MM-DD HH:MM:SS` (UTC) of seconds since the epoch.
pub fn utc(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

#[derive(Serialize)]
struct JsonRun {
    run: usize,
    started_utc: String,
    command: &'static str,
    pipeline_hash: String,
    program_version: String,
    ran: usize,
    cached: usize,
    failed: usize,
    skipped: usize,
    seconds: f64,
    record: String,
}

/// `dragflow log`.
#[derive(clap::Args)]
pub struct LogCmd {
    /// The pipeline file.
    pipeline: std::path::PathBuf,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

impl LogCmd {
    /// Runs the command.
    pub fn exec(self, ctx: &Ctx) -> CmdResult {
        log(ctx, &self.pipeline, self.json)
    }
}

/// Lists the recorded runs of the pipeline at `path`.
pub fn log(ctx: &Ctx, path: &Path, json: bool) -> CmdResult {
    let pipeline = path
        .canonicalize()
        .map_err(|e| CliError::bad_input(format!("error: {}: {e}", path.display())))?;
    let cache = cache_dir(ctx, Some(&pipeline));
    let runs = runs_of(&cache, &pipeline);
    let rows: Vec<JsonRun> = runs
        .iter()
        .enumerate()
        .map(|(i, (file, r))| {
            let count = |s: Status| r.nodes.iter().filter(|n| n.status == s).count();
            JsonRun {
                run: i + 1,
                started_utc: utc(r.started_unix),
                command: r.command.as_str(),
                pipeline_hash: r.pipeline_hash.short(),
                program_version: r.program_version.clone(),
                ran: count(Status::Ran),
                cached: count(Status::Cached),
                failed: count(Status::Failed),
                skipped: count(Status::Skipped),
                seconds: (r.seconds * 1000.0).round() / 1000.0,
                record: file.display().to_string(),
            }
        })
        .collect();
    if json {
        println!("{}", serde_json::to_string(&rows).unwrap_or_default());
        return Ok(0);
    }
    if rows.is_empty() {
        println!(
            "no runs of {} are recorded in {}",
            path.display(),
            cache.display()
        );
        return Ok(0);
    }
    println!(
        "{:>4}  {:<19}  {:<7}  {:<12}  {:>6} {:>6} {:>6} {:>7}  {:>9}",
        "run",
        "started (UTC)",
        "command",
        "pipeline",
        "ran",
        "cached",
        "failed",
        "skipped",
        "seconds"
    );
    for r in &rows {
        println!(
            "{:>4}  {:<19}  {:<7}  {:<12}  {:>6} {:>6} {:>6} {:>7}  {:>9.2}",
            r.run,
            r.started_utc,
            r.command,
            r.pipeline_hash,
            r.ran,
            r.cached,
            r.failed,
            r.skipped,
            r.seconds
        );
    }
    Ok(0)
}

#[cfg(test)]
mod tests {
    #[test]
    fn utc_dates_follow_the_calendar() {
        assert_eq!(super::utc(0), "1970-01-01 00:00:00");
        assert_eq!(super::utc(951_782_400), "2000-02-29 00:00:00");
        assert_eq!(super::utc(1_797_617_529), "2026-12-18 18:12:09");
    }
}
