//! The `[executor]` table: which executor, and for Slurm the resources per kind, the
//! polling interval, retries and extra `sbatch` arguments.
//!
//! ```toml
//! [executor]
//! kind = "slurm"
//! poll_seconds = 2
//! retries = 2
//! sbatch_args = ["--account=drops"]
//!
//! [executor.resources]            # every kind
//! cpus = 1
//! mem = "2G"
//! time = "00:30:00"
//! partition = "short"
//!
//! [executor.resources."render.views"]   # one kind
//! cpus = 4
//! mem = "8G"
//! ```

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// Resources of one Slurm job (a field left out is left to Slurm's defaults, or to the
/// table it overrides).
#[derive(Clone, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Resources {
    /// `--cpus-per-task`.
    pub cpus: Option<u32>,
    /// `--mem`, e.g. `"2G"` or `"500M"`.
    pub mem: Option<String>,
    /// `--time`, e.g. `"00:30:00"` or `"90"` (minutes).
    pub time: Option<String>,
    /// `--partition`.
    pub partition: Option<String>,
}

impl Resources {
    /// `self` with the fields `over` sets replaced.
    pub fn overridden_by(&self, over: &Resources) -> Resources {
        Resources {
            cpus: over.cpus.or(self.cpus),
            mem: over.mem.clone().or_else(|| self.mem.clone()),
            time: over.time.clone().or_else(|| self.time.clone()),
            partition: over.partition.clone().or_else(|| self.partition.clone()),
        }
    }

    /// The `sbatch` options for these resources.
    pub fn sbatch_args(&self) -> Vec<String> {
        let mut args = Vec::new();
        if let Some(c) = self.cpus {
            args.push(format!("--cpus-per-task={c}"));
        }
        if let Some(m) = &self.mem {
            args.push(format!("--mem={m}"));
        }
        if let Some(t) = &self.time {
            args.push(format!("--time={t}"));
        }
        if let Some(p) = &self.partition {
            args.push(format!("--partition={p}"));
        }
        args
    }

    fn check(&self, what: &str) -> Result<(), String> {
        if self.cpus == Some(0) {
            return Err(format!("{what}: cpus must be at least 1"));
        }
        if let Some(m) = &self.mem {
            let digits = m.trim_end_matches(['K', 'M', 'G', 'T']);
            if digits.is_empty() || !digits.chars().all(|c| c.is_ascii_digit()) {
                return Err(format!(
                    "{what}: mem = {m:?} is not a Slurm size (a number with an optional K, M, G or T)"
                ));
            }
        }
        if let Some(t) = &self.time
            && (t.is_empty()
                || !t
                    .chars()
                    .all(|c| c.is_ascii_digit() || c == ':' || c == '-'))
        {
            return Err(format!(
                "{what}: time = {t:?} is not a Slurm time (minutes, MM:SS, HH:MM:SS or D-HH:MM:SS)"
            ));
        }
        for (name, v) in [("partition", &self.partition), ("mem", &self.mem)] {
            if let Some(v) = v
                && v.chars()
                    .any(|c| c.is_whitespace() || c == '\'' || c == '"')
            {
                return Err(format!("{what}: {name} = {v:?} has spaces or quotes"));
            }
        }
        Ok(())
    }
}

/// Which executor runs the instances.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ExecutorKind {
    /// Worker threads in this process.
    #[default]
    Local,
    /// One Slurm job (array task) per instance.
    Slurm,
}

/// The `[executor]` table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExecutorConfig {
    /// `local` (default) or `slurm`.
    #[serde(default)]
    pub kind: ExecutorKind,
    /// Seconds between two status polls (one `squeue` call for all jobs).
    #[serde(default = "default_poll")]
    pub poll_seconds: f64,
    /// How often a job that Slurm ended abnormally (node failure, time limit, out of
    /// memory, preemption) is submitted again before the instance fails.
    #[serde(default = "default_retries")]
    pub retries: u32,
    /// How long every status query may fail (Slurm's controller down or unreachable)
    /// before the outstanding instances fail.
    #[serde(default = "default_give_up")]
    pub give_up_seconds: f64,
    /// Extra `sbatch` arguments for every job (e.g. `--account=...`, `--qos=...`).
    #[serde(default)]
    pub sbatch_args: Vec<String>,
    /// The most tasks in one job array (split beyond; Slurm's `MaxArraySize` − 1).
    #[serde(default = "default_max_array")]
    pub max_array: usize,
    /// Resources for every kind, then per kind name (parsed by hand: see
    /// [`ExecutorConfig::from_json`]).
    #[serde(skip)]
    pub resources: ResourceTable,
}

/// `[executor.resources]`: defaults, and tables per kind name.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ResourceTable {
    /// The defaults.
    pub default: Resources,
    /// Kind name -> overrides (the keys of the sub-tables).
    pub per_kind: BTreeMap<String, Resources>,
}

fn default_poll() -> f64 {
    1.0
}
fn default_give_up() -> f64 {
    600.0
}
fn default_retries() -> u32 {
    1
}
fn default_max_array() -> usize {
    1000
}

impl Default for ExecutorConfig {
    fn default() -> Self {
        ExecutorConfig {
            kind: ExecutorKind::Local,
            poll_seconds: default_poll(),
            give_up_seconds: default_give_up(),
            retries: default_retries(),
            sbatch_args: Vec::new(),
            max_array: default_max_array(),
            resources: ResourceTable::default(),
        }
    }
}

impl ExecutorConfig {
    /// Parses and checks the table (as JSON); `known_kind` says whether a kind name exists,
    /// so that a misspelt resource table is refused instead of silently unused.
    pub fn from_json(
        value: &serde_json::Value,
        known_kind: &dyn Fn(&str) -> bool,
    ) -> Result<ExecutorConfig, String> {
        let mut value = value.clone();
        // The per-kind tables sit beside the default fields; split them before serde
        // (a flattened map would also swallow the default fields).
        let mut per_kind = BTreeMap::new();
        let mut default = serde_json::Map::new();
        if let Some(res) = value.get_mut("resources").and_then(|r| r.as_object_mut()) {
            for (k, v) in std::mem::take(res) {
                if v.is_object() {
                    if !known_kind(&k) {
                        return Err(format!(
                            "[executor.resources.\"{k}\"]: there is no node kind `{k}` (see `dragflow nodes`)"
                        ));
                    }
                    let r: Resources = serde_json::from_value(v)
                        .map_err(|e| format!("[executor.resources.\"{k}\"]: {e}"))?;
                    r.check(&format!("[executor.resources.\"{k}\"]"))?;
                    per_kind.insert(k, r);
                } else {
                    default.insert(k, v);
                }
            }
        }
        if let Some(obj) = value.as_object_mut() {
            obj.remove("resources");
        }
        let mut config: ExecutorConfig =
            serde_json::from_value(value).map_err(|e| format!("[executor]: {e}"))?;
        let default: Resources = serde_json::from_value(serde_json::Value::Object(default))
            .map_err(|e| format!("[executor.resources]: {e}"))?;
        default.check("[executor.resources]")?;
        config.resources = ResourceTable { default, per_kind };
        if !(config.poll_seconds.is_finite()
            && config.poll_seconds > 0.0
            && config.poll_seconds <= 3600.0)
        {
            return Err(format!(
                "[executor]: poll_seconds = {} must be more than 0 and at most 3600",
                config.poll_seconds
            ));
        }
        if !(config.give_up_seconds.is_finite()
            && config.give_up_seconds > 0.0
            && config.give_up_seconds <= 7.0 * 86400.0)
        {
            return Err(format!(
                "[executor]: give_up_seconds = {} must be more than 0 and at most a week",
                config.give_up_seconds
            ));
        }
        if config.max_array == 0 {
            return Err("[executor]: max_array must be at least 1".into());
        }
        Ok(config)
    }

    /// The resources of a kind.
    pub fn resources_of(&self, kind: &str) -> Resources {
        match self.resources.per_kind.get(kind) {
            Some(over) => self.resources.default.overridden_by(over),
            None => self.resources.default.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<ExecutorConfig, String> {
        let t: toml::Table = toml::from_str(text).map_err(|e| e.to_string())?;
        let v = serde_json::to_value(&t["executor"]).map_err(|e| e.to_string())?;
        ExecutorConfig::from_json(&v, &|k| k == "render.views" || k == "exec")
    }

    #[test]
    fn defaults_and_per_kind_overrides_merge_field_by_field() {
        let c = parse(
            r#"
[executor]
kind = "slurm"
retries = 3
[executor.resources]
cpus = 1
mem = "2G"
partition = "short"
[executor.resources."render.views"]
cpus = 4
time = "01:00:00"
"#,
        )
        .unwrap();
        assert_eq!(c.kind, ExecutorKind::Slurm);
        assert_eq!(c.retries, 3);
        assert_eq!(c.poll_seconds, 1.0);
        let r = c.resources_of("render.views");
        assert_eq!(
            r.sbatch_args(),
            [
                "--cpus-per-task=4",
                "--mem=2G",
                "--time=01:00:00",
                "--partition=short"
            ]
        );
        assert_eq!(
            c.resources_of("exec").sbatch_args(),
            ["--cpus-per-task=1", "--mem=2G", "--partition=short"]
        );
    }

    #[test]
    fn mistakes_are_refused_with_the_table_named() {
        let bad = [
            ("[executor]\nkind = \"pbs\"", "[executor]"),
            ("[executor]\npoll = 2", "unknown field `poll`"),
            ("[executor]\npoll_seconds = 0", "poll_seconds"),
            (
                "[executor.resources.\"render.view\"]\ncpus = 2",
                "no node kind `render.view`",
            ),
            ("[executor.resources]\nmem = \"lots\"", "not a Slurm size"),
            ("[executor.resources]\ncpus = 0", "at least 1"),
            (
                "[executor.resources]\ntime = \"1 hour\"",
                "not a Slurm time",
            ),
            ("[executor.resources]\ngpus = 1", "unknown field `gpus`"),
            (
                "[executor.resources.exec]\npartition = \"a b\"",
                "spaces or quotes",
            ),
        ];
        for (text, want) in bad {
            let e = parse(text).unwrap_err();
            assert!(e.contains(want), "{text}: {e}");
        }
    }
}
