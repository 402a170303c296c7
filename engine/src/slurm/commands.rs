//! Talking to Slurm: `sbatch`, one `squeue` (and, for jobs it no longer knows, one
//! `sacct`) per poll, `scancel`. Behind a trait so that the executor's bookkeeping can be
//! tested without a cluster.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

/// One array task: (job id, task index).
pub type TaskId = (u64, u32);

/// What Slurm says of a task.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TaskState {
    /// `PENDING`, `RUNNING`, `COMPLETED`, `TIMEOUT`, ...
    pub state: String,
    /// Slurm's reason (`Resources`, `NonZeroExitCode`, `None`, ...).
    pub reason: String,
}

/// How a task stands, from its state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Waiting or running.
    Active,
    /// Ended normally.
    Completed,
    /// Ended by the cluster (node failure, time limit, memory, preemption) or a worker
    /// that died: worth another try.
    Retryable,
    /// Ended in a way another try will not change (cancelled by someone).
    Final,
}

impl TaskState {
    /// The phase of this state.
    pub fn phase(&self) -> Phase {
        // sacct writes "CANCELLED by 1000"; squeue writes "CANCELLED".
        let state = self.state.split_whitespace().next().unwrap_or("");
        match state {
            "COMPLETED" => Phase::Completed,
            "NODE_FAIL" | "TIMEOUT" | "OUT_OF_MEMORY" | "PREEMPTED" | "BOOT_FAIL" | "FAILED"
            | "DEADLINE" => Phase::Retryable,
            "CANCELLED" | "REVOKED" => Phase::Final,
            _ => Phase::Active,
        }
    }
}

/// What the executor needs of Slurm.
pub trait Scheduler: Send + Sync {
    /// Submits `script` with `args`, with `env` added to sbatch's environment (which
    /// Slurm hands to the job); returns the job id.
    fn sbatch(
        &self,
        script: &Path,
        args: &[String],
        env: &[(String, String)],
    ) -> Result<u64, String>;
    /// The states of every task of `jobs` that Slurm still knows (one call).
    fn states(&self, jobs: &[u64]) -> Result<BTreeMap<TaskId, TaskState>, String>;
    /// The states of tasks of `jobs` from the accounting database (one call); empty
    /// where there is none.
    fn accounting(&self, jobs: &[u64]) -> BTreeMap<TaskId, TaskState>;
    /// Cancels `jobs` (one call).
    fn cancel(&self, jobs: &[u64]);
}

/// The real commands, from `PATH`.
pub struct SlurmCommands;

fn run(cmd: &mut Command) -> Result<String, String> {
    use std::os::unix::process::CommandExt;
    // A process group of its own: the Ctrl-C meant for the controller must not kill an
    // `sbatch` halfway (its array would exist, unknown to us and never cancelled).
    cmd.process_group(0);
    let name = format!("{:?}", cmd.get_program());
    let out = cmd
        .output()
        .map_err(|e| format!("could not start {name}: {e} (is Slurm installed here?)"))?;
    if !out.status.success() {
        return Err(format!(
            "{name} failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

fn job_list(jobs: &[u64]) -> String {
    jobs.iter()
        .map(u64::to_string)
        .collect::<Vec<_>>()
        .join(",")
}

impl Scheduler for SlurmCommands {
    fn sbatch(
        &self,
        script: &Path,
        args: &[String],
        env: &[(String, String)],
    ) -> Result<u64, String> {
        let out = run(Command::new("sbatch")
            .envs(env.iter().map(|(k, v)| (k, v)))
            .arg("--parsable")
            .args(args)
            .arg(script))?;
        parse_job_id(&out).ok_or_else(|| format!("sbatch printed no job id: {out:?}"))
    }

    fn states(&self, jobs: &[u64]) -> Result<BTreeMap<TaskId, TaskState>, String> {
        let format = ["-h", "-r", "--states=all", "-o", "%i|%T|%r"];
        match run(Command::new("squeue")
            .args(format)
            .arg("-j")
            .arg(job_list(jobs)))
        {
            Ok(out) => Ok(parse_states(&out)),
            // A job Slurm has forgotten makes `-j` fail for the whole list: ask for all
            // of this user's jobs instead and keep ours.
            Err(_) => {
                let out = run(Command::new("squeue").args(format).arg("--me"))?;
                let mut states = parse_states(&out);
                states.retain(|(j, _), _| jobs.contains(j));
                Ok(states)
            }
        }
    }

    fn accounting(&self, jobs: &[u64]) -> BTreeMap<TaskId, TaskState> {
        run(Command::new("sacct")
            .args(["-n", "-P", "-X", "-o", "JobID,State,Reason", "-j"])
            .arg(job_list(jobs)))
        .map(|out| parse_states(&out))
        .unwrap_or_default()
    }

    fn cancel(&self, jobs: &[u64]) {
        if jobs.is_empty() {
            return;
        }
        if let Err(e) = run(Command::new("scancel").args(jobs.iter().map(u64::to_string))) {
            tracing::warn!("cancelling Slurm jobs: {e}");
        }
    }
}

/// The job id `sbatch --parsable` prints (`123` or `123;cluster`).
pub fn parse_job_id(out: &str) -> Option<u64> {
    out.lines()
        .rev()
        .find(|l| !l.trim().is_empty())?
        .trim()
        .split(';')
        .next()?
        .parse()
        .ok()
}

/// Lines of `JOB_TASK|STATE|REASON` (squeue `-r -o %i|%T|%r`, or sacct `-P`); lines of
/// other shapes (a job without array tasks, a step `123_4.batch`) are skipped.
pub fn parse_states(out: &str) -> BTreeMap<TaskId, TaskState> {
    let mut states = BTreeMap::new();
    for line in out.lines() {
        let mut parts = line.trim().splitn(3, '|');
        let (Some(id), Some(state)) = (parts.next(), parts.next()) else {
            continue;
        };
        let Some((job, task)) = id.split_once('_') else {
            continue;
        };
        let (Ok(job), Ok(task)) = (job.parse::<u64>(), task.parse::<u32>()) else {
            continue;
        };
        states.insert(
            (job, task),
            TaskState {
                state: state.trim().to_string(),
                reason: parts.next().unwrap_or("").trim().to_string(),
            },
        );
    }
    states
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn job_ids_and_states_parse_as_slurm_prints_them() {
        assert_eq!(parse_job_id("4711\n"), Some(4711));
        assert_eq!(parse_job_id("4711;cluster2\n"), Some(4711));
        assert_eq!(parse_job_id("sbatch: warning\n"), None);
        let s = parse_states(
            "12_0|RUNNING|None\n12_1|PENDING|Resources\n13_4|TIMEOUT|TimeLimit\n\
             14|RUNNING|None\n13_4.batch|CANCELLED|\n15_[2-9]|PENDING|Priority\n\
             16_0|CANCELLED by 0|None\n",
        );
        assert_eq!(s.len(), 4);
        assert_eq!(s[&(12, 1)].reason, "Resources");
        assert_eq!(s[&(13, 4)].phase(), Phase::Retryable);
        assert_eq!(s[&(12, 0)].phase(), Phase::Active);
        assert_eq!(s[&(16, 0)].phase(), Phase::Final);
        let done = TaskState {
            state: "COMPLETED".into(),
            reason: "None".into(),
        };
        assert_eq!(done.phase(), Phase::Completed);
    }
}
