//! `dragflow show`: summarise an artifact or write it out as ordinary files.

use std::path::Path;

use dragflow_engine::Artifact;
use dragflow_engine::record::Status;

use super::{CliError, CmdResult, Ctx, Loaded, load};

/// Splits `ID[.PORT]`, where ID may be an instance id with brackets.
fn split_target(l: &Loaded, target: &str) -> Result<(Vec<usize>, Option<String>), CliError> {
    let sel = l.graph.select(target);
    if !sel.is_empty() {
        return Ok((sel, None));
    }
    if let Some((id, port)) = target.rsplit_once('.')
        && !port.contains(']')
    {
        let sel = l.graph.select(id);
        if !sel.is_empty() {
            return Ok((sel, Some(port.to_string())));
        }
    }
    super::select(l, target).map(|s| (s, None))
}

/// `dragflow show`.
#[derive(clap::Args)]
pub struct ShowCmd {
    #[command(flatten)]
    p: super::args::PipelineArgs,
    /// ID or ID.PORT (instances: `track[particle=p017].out`).
    target: String,
    /// Write the files into this directory.
    #[arg(long)]
    out: Option<std::path::PathBuf>,
}

impl ShowCmd {
    /// Runs the command.
    pub fn exec(self, ctx: &Ctx) -> CmdResult {
        show(
            ctx,
            &self.p.pipeline,
            &self.p.set,
            &self.target,
            self.out.as_deref(),
        )
    }
}

/// `dragflow show`: a summary of the target, or its files written into `out`.
pub fn show(
    ctx: &Ctx,
    path: &Path,
    sets: &[String],
    target: &str,
    out: Option<&Path>,
) -> CmdResult {
    let l = load(path, sets)?;
    let (sel, port) = split_target(&l, target)?;
    let (store, records) = super::run::plan_records(ctx, &l, path)?;
    let many = sel.len() > 1;
    for i in sel {
        let rec = &records[i];
        if rec.status != Status::Cached {
            return Err(CliError::failed(format!(
                "error: {} has not been computed for the pipeline as it is now ({}: {}); run `dragflow run {}` first",
                rec.id,
                rec.status.as_str(),
                rec.reason,
                path.display()
            )));
        }
        let inst = &l.graph.instances[i];
        let ports: Vec<String> = match &port {
            Some(p) if rec.outputs.contains_key(p) => vec![p.clone()],
            Some(p) => {
                return Err(CliError::bad_input(format!(
                    "error: {} has no output `{p}`; outputs are: {}",
                    rec.id,
                    rec.outputs.keys().cloned().collect::<Vec<_>>().join(", ")
                )));
            }
            None => rec.outputs.keys().cloned().collect(),
        };
        for p in ports {
            let artifact = artifact_of(&l, &store, i, &p, &rec.outputs[&p])?;
            match out {
                Some(dir) => {
                    let mut dest = dir.to_path_buf();
                    if many {
                        dest.push(&inst.id);
                    }
                    if rec.outputs.len() > 1 && port.is_none() {
                        dest.push(&p);
                    }
                    let written = dragflow_nodes::artifacts::export(&store, &artifact, &dest)
                        .map_err(|e| CliError::failed(format!("error: {e}")))?;
                    if !ctx.quiet {
                        eprintln!(
                            "{}.{p}: wrote {} file(s) to {}",
                            rec.id,
                            written.len(),
                            dest.display()
                        );
                    }
                }
                None => {
                    println!("{}.{p}", rec.id);
                    let s = dragflow_nodes::artifacts::summarize(&store, &artifact)
                        .map_err(|e| CliError::failed(format!("error: {e}")))?;
                    print!("{s}");
                }
            }
        }
    }
    Ok(0)
}

/// The artifact behind an output hash; source kinds are rescanned for their file paths.
fn artifact_of(
    l: &Loaded,
    store: &dragflow_cache::Store,
    i: usize,
    port: &str,
    hash: &dragflow_cache::Hash,
) -> Result<Artifact, CliError> {
    let inst = &l.graph.instances[i];
    let scan = inst.kind.scan(&dragflow_engine::ScanContext {
        params: &inst.params,
        base_dir: &l.pipeline.base_dir,
        store,
    });
    if let Some(Ok(outs)) = scan
        && let Some(a) = outs.get(port)
    {
        return Ok(a.clone());
    }
    store
        .read_tree(hash)
        .map(Artifact::stored)
        .map_err(|e| CliError::failed(format!("error: {e}")))
}
