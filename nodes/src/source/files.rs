//! `files`: files from disk by glob pattern or explicit path.
//!
//! Recordings run to hundreds of gigabytes, so the files are never copied into the
//! cache: the artifact references them by path and content hash. Hashing goes through
//! the store's stat cache, so unchanged files cost one `stat` each, and changed files are
//! noticed on every run (including dry runs).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dragflow_cache::{Tree, TreeEntry};
use dragflow_engine::{
    Artifact, KindSpec, NodeContext, NodeError, NodeKind, ParamIssue, ParamSpec, ParamType, Params,
    PortSpec, ScanContext,
};
use rayon::prelude::*;
use serde::Deserialize;
use serde_json::json;

/// The `files` kind.
pub struct Files {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct FilesParams {
    glob: Vec<String>,
    paths: Vec<String>,
    allow_empty: bool,
}

impl Files {
    /// The kind with its spec.
    pub fn new() -> Files {
        Files {
            spec: KindSpec {
                name: "files".into(),
                version: 1,
                summary: "Files from disk, by glob pattern or path, content-hashed and sorted".into(),
                doc: "Paths are relative to the pipeline file. A file matched by `glob` is named by its path \
                      below the pattern's fixed leading directories (`data/frames/*.png` gives `0001.png`); a \
                      file in `paths` by its file name. Files are referenced, not copied into the cache."
                    .into(),
                inputs: vec![],
                any_inputs: None,
                outputs: vec![PortSpec::new("files", "FileSet", "the matched files")],
                params: vec![
                    ParamSpec::optional("glob", ParamType::List(Box::new(ParamType::Str)), json!([]), "glob patterns (`*`, `?`, `[...]`, `**`)"),
                    ParamSpec::optional("paths", ParamType::List(Box::new(ParamType::Path)), json!([]), "explicit files"),
                    ParamSpec::optional("allow_empty", ParamType::Bool, json!(false), "accept patterns that match nothing"),
                ],
            },
        }
    }
}

impl Default for Files {
    fn default() -> Self {
        Files::new()
    }
}

/// The leading directories of a pattern that contain no wildcard.
fn literal_prefix(pattern: &str) -> PathBuf {
    let mut prefix = PathBuf::new();
    let comps: Vec<&str> = pattern.split('/').collect();
    for c in &comps[..comps.len().saturating_sub(1)] {
        if c.contains(['*', '?', '[']) {
            break;
        }
        prefix.push(c);
    }
    prefix
}

fn resolve(base: &Path, p: &str) -> PathBuf {
    let path = Path::new(p);
    if path.is_absolute() {
        path.to_path_buf()
    } else {
        base.join(path)
    }
}

impl NodeKind for Files {
    fn spec(&self) -> &KindSpec {
        &self.spec
    }

    fn check(&self, params: &Params, _wired: &[String]) -> Vec<ParamIssue> {
        let mut issues = Vec::new();
        let Ok(p) = dragflow_engine::context::params_as::<FilesParams>(params) else {
            return issues;
        };
        if p.glob.is_empty() && p.paths.is_empty() {
            issues.push(ParamIssue {
                param: "glob".into(),
                message: "`files` needs `glob` or `paths`".into(),
                hint: Some("e.g. `glob = \"frames/*.png\"`".into()),
            });
        }
        for g in &p.glob {
            if let Err(e) = glob::Pattern::new(g) {
                issues.push(ParamIssue {
                    param: "glob".into(),
                    message: format!("bad glob pattern `{g}`: {e}"),
                    hint: None,
                });
            }
        }
        issues
    }

    fn scan(&self, ctx: &ScanContext<'_>) -> Option<Result<BTreeMap<String, Artifact>, NodeError>> {
        Some(scan_files(ctx))
    }

    fn run(&self, _ctx: &mut NodeContext<'_>) -> Result<(), NodeError> {
        // Never called: the engine uses `scan` for source kinds.
        Err(NodeError::new(
            "`files` is a source kind and is scanned, not run",
        ))
    }
}

fn scan_files(ctx: &ScanContext<'_>) -> Result<BTreeMap<String, Artifact>, NodeError> {
    let p: FilesParams = ctx.params_as()?;
    // name -> absolute path
    let mut found: BTreeMap<String, PathBuf> = BTreeMap::new();
    let mut add = |name: String, path: PathBuf| -> Result<(), NodeError> {
        if let Some(prev) = found.get(&name)
            && prev != &path
        {
            return Err(NodeError::new(format!(
                "two files would both be called `{name}`: {} and {}",
                prev.display(),
                path.display()
            )));
        }
        found.insert(name, path);
        Ok(())
    };
    for pattern in &p.glob {
        let full = resolve(ctx.base_dir, pattern);
        let prefix = resolve(ctx.base_dir, &literal_prefix(pattern).to_string_lossy());
        let opts = glob::MatchOptions {
            case_sensitive: true,
            require_literal_separator: true,
            require_literal_leading_dot: true,
        };
        let matches = glob::glob_with(&full.to_string_lossy(), opts)
            .map_err(|e| NodeError::new(format!("bad glob pattern `{pattern}`: {e}")))?;
        let mut n = 0;
        for m in matches {
            let path = m.map_err(|e| NodeError::new(format!("glob `{pattern}`: {e}")))?;
            if !path.is_file() {
                continue;
            }
            let rel = path
                .strip_prefix(&prefix)
                .unwrap_or(&path)
                .to_string_lossy()
                .to_string();
            add(rel, path)?;
            n += 1;
        }
        if n == 0 && !p.allow_empty {
            return Err(NodeError::new(format!(
                "glob `{pattern}` matches no files (looked in {})",
                prefix.display()
            ))
            .with_details("set `allow_empty = true` if that is expected"));
        }
    }
    for rel in &p.paths {
        let path = resolve(ctx.base_dir, rel);
        if !path.is_file() {
            return Err(NodeError::new(format!(
                "input file {} does not exist",
                path.display()
            )));
        }
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_else(|| rel.clone());
        add(name, path)?;
    }
    let entries: Vec<(String, PathBuf)> = found.into_iter().collect();
    let hashed: Vec<Result<(String, PathBuf, TreeEntry), NodeError>> = entries
        .into_par_iter()
        .map(|(name, path)| {
            let (hash, size) = ctx.store.hash_external(&path)?;
            let abs = path.canonicalize().unwrap_or(path);
            Ok((name, abs, TreeEntry { hash, size }))
        })
        .collect();
    let mut tree = Tree::new("FileSet");
    let mut externals = BTreeMap::new();
    for h in hashed {
        let (name, abs, entry) = h?;
        tree.insert(&name, entry)
            .map_err(|e| NodeError::new(format!("{}: {e}", abs.display())))?;
        externals.insert(name, abs);
    }
    let hash = tree.hash();
    Ok([(
        "files".to_string(),
        Artifact {
            tree,
            hash,
            externals,
        },
    )]
    .into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefixes() {
        assert_eq!(
            literal_prefix("data/frames/*.png"),
            PathBuf::from("data/frames")
        );
        assert_eq!(literal_prefix("data/*/x.png"), PathBuf::from("data"));
        assert_eq!(literal_prefix("*.png"), PathBuf::new());
        assert_eq!(literal_prefix("a/b/**/c.txt"), PathBuf::from("a/b"));
    }
}
