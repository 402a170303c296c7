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
        let mut issues = crate::params::decode_issues::<FilesParams>(&self.spec, params);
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

/// The first entry with a name that is not UTF-8 (and does not start with a dot, which
/// the patterns skip) in the directories that matching `comps` below `dir` lists.
fn non_utf8_name(dir: &Path, comps: &[&str], opts: glob::MatchOptions) -> Option<PathBuf> {
    use std::os::unix::ffi::OsStrExt;
    let (first, rest) = comps.split_first()?;
    if !first.contains(['*', '?', '[']) {
        return non_utf8_name(&dir.join(first), rest, opts);
    }
    let pattern = glob::Pattern::new(first).ok()?;
    let entries = std::fs::read_dir(dir).ok()?;
    for e in entries.flatten() {
        let name = e.file_name();
        if name.as_bytes().starts_with(b".") {
            continue;
        }
        let Some(text) = name.to_str() else {
            return Some(e.path());
        };
        let descend = !rest.is_empty() || *first == "**";
        // `**` descends without following links, so a link cycle cannot loop.
        let is_dir = if *first == "**" {
            e.file_type().is_ok_and(|t| t.is_dir())
        } else {
            e.path().is_dir()
        };
        if descend && is_dir && (*first == "**" || pattern.matches_with(text, opts)) {
            let below = if *first == "**" { comps } else { rest };
            if let Some(bad) = non_utf8_name(&e.path(), below, opts) {
                return Some(bad);
            }
        }
    }
    None
}

/// The paths below `start` that the pattern `full` (absolute, with `**`) matches, sorted.
///
/// Written here instead of taken from the `glob` crate, whose `**` follows links to
/// directories without remembering where it has been: a link back up the tree (`a/loop
/// -> ..`) made it walk until the path grew too long, and two such links doubled the
/// work at every level. This walk follows links to directories too (a recording folder
/// linked into a project is common) but never enters a directory twice: a link back to a
/// directory on its own way down is a cycle and an error naming the link; a directory
/// reached a second way is walked once. Like `glob`, it does not descend into hidden
/// directories (their names must be matched literally).
fn recursive_matches(
    start: &Path,
    full: &str,
    opts: glob::MatchOptions,
) -> Result<Vec<PathBuf>, String> {
    use std::os::unix::fs::MetadataExt;
    let pattern = glob::Pattern::new(full).map_err(|e| format!("bad glob pattern: {e}"))?;
    let mut out = Vec::new();
    let Ok(meta) = std::fs::metadata(start) else {
        return Ok(out);
    };
    if !meta.is_dir() {
        return Ok(out);
    }
    let mut seen = std::collections::BTreeSet::new();
    seen.insert((meta.dev(), meta.ino()));
    // (directory, the (device, inode) of every directory on its way down).
    let mut stack = vec![(start.to_path_buf(), vec![(meta.dev(), meta.ino())])];
    while let Some((dir, above)) = stack.pop() {
        // An unreadable directory is an error, as with `glob`: skipping it would drop
        // frames without a word.
        let entries = std::fs::read_dir(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        // Sorted, so that which way a directory reached twice is walked does not depend
        // on the file system's listing order.
        let mut entries = entries
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| format!("{}: {e}", dir.display()))?;
        entries.sort_by_key(|e| e.file_name());
        for e in entries {
            let path = e.path();
            let Ok(meta) = std::fs::metadata(&path) else {
                continue; // a dangling link
            };
            if meta.is_dir() {
                if e.file_name().to_string_lossy().starts_with('.') {
                    continue;
                }
                let id = (meta.dev(), meta.ino());
                if above.contains(&id) {
                    return Err(format!(
                        "{} leads back to a directory above it (a cycle of symbolic links);                          remove the link or list the files in `paths`",
                        path.display()
                    ));
                }
                if seen.insert(id) {
                    let mut down = above.clone();
                    down.push(id);
                    stack.push((path.clone(), down));
                }
            }
            if pattern.matches_path_with(&path, opts) {
                out.push(path);
            }
        }
    }
    out.sort();
    Ok(out)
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
        // Glob patterns are text: a directory whose name is not UTF-8 would be matched in
        // its lossy spelling, which names no directory, and report "matches no files".
        if full.to_str().is_none() {
            return Err(NodeError::new(format!(
                "glob `{pattern}`: the path {} is not valid UTF-8, which glob patterns cannot match",
                full.display()
            ))
            .with_details("rename the directory, or list the files in `paths`"));
        }
        let opts = glob::MatchOptions {
            case_sensitive: true,
            require_literal_separator: true,
            require_literal_leading_dot: true,
        };
        // The glob crate panics on a name that is not UTF-8 in a directory it lists;
        // find such a name first and say which.
        let comps: Vec<&str> = pattern.split('/').collect();
        let fixed = comps[..comps.len().saturating_sub(1)]
            .iter()
            .take_while(|c| !c.contains(['*', '?', '[']))
            .count();
        let start = resolve(ctx.base_dir, &comps[..fixed].join("/"));
        if let Some(bad) = non_utf8_name(&start, &comps[fixed..], opts) {
            return Err(NodeError::new(format!(
                "glob `{pattern}`: {} has a name that is not valid UTF-8, which glob patterns cannot match",
                bad.display()
            ))
            .with_details("rename the file, or list it in `paths`"));
        }
        let matched: Vec<PathBuf> = if comps.contains(&"**") {
            recursive_matches(&start, &full.to_string_lossy(), opts)
                .map_err(|e| NodeError::new(format!("glob `{pattern}`: {e}")))?
        } else {
            glob::glob_with(&full.to_string_lossy(), opts)
                .map_err(|e| NodeError::new(format!("bad glob pattern `{pattern}`: {e}")))?
                .collect::<Result<_, _>>()
                .map_err(|e| NodeError::new(format!("glob `{pattern}`: {e}")))?
        };
        let mut n = 0;
        let mut dirs = Vec::new();
        for path in matched {
            if !path.is_file() {
                if path.is_dir() {
                    dirs.push(path.display().to_string());
                }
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
            let why = if dirs.is_empty() {
                String::new()
            } else {
                format!(", only directories: {}", dirs.join(", "))
            };
            return Err(NodeError::new(format!(
                "glob `{pattern}` matches no files (looked in {}{why})",
                prefix.display()
            ))
            .with_details("set `allow_empty = true` if that is expected"));
        }
    }
    for rel in &p.paths {
        let path = resolve(ctx.base_dir, rel);
        if path.is_dir() {
            return Err(NodeError::new(format!(
                "input file {} is a directory, not a file",
                path.display()
            ))
            .with_details(
                "`paths` lists files; take a directory's files with `glob = [\"DIR/*\"]`",
            ));
        }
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

    #[test]
    fn names_that_are_not_utf8_are_found_before_globbing() {
        use std::os::unix::ffi::OsStrExt;
        let d = tempfile::tempdir().unwrap();
        let deep = d.path().join("rec/left");
        std::fs::create_dir_all(&deep).unwrap();
        std::fs::write(deep.join("0001.png"), b"").unwrap();
        let opts = glob::MatchOptions {
            case_sensitive: true,
            require_literal_separator: true,
            require_literal_leading_dot: true,
        };
        assert_eq!(non_utf8_name(d.path(), &["rec", "**", "*.png"], opts), None);
        let bad = deep.join(std::ffi::OsStr::from_bytes(b"00\xff2.png"));
        std::fs::write(&bad, b"").unwrap();
        assert_eq!(
            non_utf8_name(d.path(), &["rec", "**", "*.png"], opts),
            Some(bad.clone())
        );
        assert_eq!(
            non_utf8_name(d.path(), &["rec", "*", "*.png"], opts),
            Some(bad)
        );
        // Directories the pattern does not list are not looked at.
        assert_eq!(
            non_utf8_name(d.path(), &["rec", "right", "*.png"], opts),
            None
        );
    }

    fn opts() -> glob::MatchOptions {
        glob::MatchOptions {
            case_sensitive: true,
            require_literal_separator: true,
            require_literal_leading_dot: true,
        }
    }

    #[test]
    fn double_star_matches_what_the_glob_crate_matches_without_links() {
        let d = tempfile::tempdir().unwrap();
        let r = d.path();
        for f in [
            "a/x.png",
            "a/b/y.png",
            "a/b/c/z.png",
            "a/b/n.txt",
            "a/.hidden/h.png",
            "top.png",
        ] {
            std::fs::create_dir_all(r.join(f).parent().unwrap()).unwrap();
            std::fs::write(r.join(f), b"").unwrap();
        }
        for pat in ["a/**/*.png", "**/*.png", "a/**/c/*.png", "a/b/**/*"] {
            let full = r.join(pat).to_string_lossy().to_string();
            let start = r.join(literal_prefix(pat));
            let ours = recursive_matches(&start, &full, opts()).unwrap();
            let mut theirs: Vec<PathBuf> = glob::glob_with(&full, opts())
                .unwrap()
                .map(Result::unwrap)
                .collect();
            theirs.sort();
            assert_eq!(ours, theirs, "{pat}");
        }
    }

    #[test]
    fn a_link_cycle_is_named_and_a_second_way_in_is_walked_once() {
        let d = tempfile::tempdir().unwrap();
        let r = d.path();
        std::fs::create_dir_all(r.join("rec/left")).unwrap();
        std::fs::write(r.join("rec/left/0001.png"), b"").unwrap();
        // Two links back up: the glob crate walked 2^depth paths until they grew too long.
        std::os::unix::fs::symlink("..", r.join("rec/left/up")).unwrap();
        std::os::unix::fs::symlink("../..", r.join("rec/left/upup")).unwrap();
        let full = r.join("rec/**/*.png").to_string_lossy().to_string();
        let e = recursive_matches(&r.join("rec"), &full, opts()).unwrap_err();
        assert!(e.contains("rec/left/up") && e.contains("cycle"), "{e}");
        // A data folder linked in twice (no cycle): its files once, under the first name.
        let d2 = tempfile::tempdir().unwrap();
        let data = d2.path().join("data");
        std::fs::create_dir_all(&data).unwrap();
        std::fs::write(data.join("f.png"), b"").unwrap();
        std::fs::create_dir_all(r.join("p")).unwrap();
        std::os::unix::fs::symlink(&data, r.join("p/one")).unwrap();
        std::os::unix::fs::symlink(&data, r.join("p/two")).unwrap();
        let full = r.join("p/**/*.png").to_string_lossy().to_string();
        let got = recursive_matches(&r.join("p"), &full, opts()).unwrap();
        assert_eq!(got, vec![r.join("p/one/f.png")]);
    }
}
