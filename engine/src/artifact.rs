//! Artifacts: the values on the edges of a pipeline.

use std::collections::BTreeMap;
use std::path::PathBuf;

use dragflow_cache::{Hash, Tree};

/// An artifact: a typed tree of files, plus, for files that live outside the cache (inputs
/// from disk, referenced by path and content hash), where each of them is.
#[derive(Clone, Debug, PartialEq)]
pub struct Artifact {
    /// Type and files.
    pub tree: Tree,
    /// Hash of the tree's canonical encoding: equal content, equal hash.
    pub hash: Hash,
    /// Relative path -> absolute file on disk, for files not stored in the cache.
    pub externals: BTreeMap<String, PathBuf>,
}

impl Artifact {
    /// An artifact whose files are all in the cache.
    pub fn stored(tree: Tree) -> Artifact {
        let hash = tree.hash();
        Artifact {
            tree,
            hash,
            externals: BTreeMap::new(),
        }
    }

    /// The artifact type.
    pub fn ty(&self) -> &str {
        &self.tree.kind
    }
}

/// Types that are a `FileSet` with a known content: they feed any `FileSet` port, and
/// a plain `FileSet` (files from disk, an external command's output) feeds their ports,
/// the receiving kind checking the content when it runs.
const FILE_SET_REFINEMENTS: [&str; 1] = ["ImageSet"];

/// Tables with a known set of columns (a particle `Track`, its `Orientations`, `FlowAreas` and `Coefficients`): they feed any `Table` port,
/// but a plain `Table` does not feed theirs.
const TABLE_REFINEMENTS: [&str; 4] = ["Track", "Orientations", "FlowAreas", "Coefficients"];

/// Whether an output of type `produced` may feed an input port of type `accepted`.
pub fn types_compatible(produced: &str, accepted: &str) -> bool {
    let refines_files = |a: &str, b: &str| a == "FileSet" && FILE_SET_REFINEMENTS.contains(&b);
    let is_table = accepted == "Table" && TABLE_REFINEMENTS.contains(&produced);
    is_table
        || accepted == crate::spec::ANY
        || produced == crate::spec::ANY
        || produced == accepted
        || refines_files(produced, accepted)
        || refines_files(accepted, produced)
}

/// One artifact arriving at an input port; `item` names the instance it came from when
/// the port gathers several (fan-in).
#[derive(Clone, Debug)]
pub struct InputItem {
    /// Item key of the producing instance (`p017`), if it was fanned out.
    pub item: Option<String>,
    /// The artifact.
    pub artifact: Artifact,
}

#[cfg(test)]
mod tests {
    use super::types_compatible;

    #[test]
    fn file_sets_and_image_sets_feed_each_other_but_nothing_else() {
        assert!(types_compatible("FileSet", "ImageSet"));
        assert!(types_compatible("ImageSet", "FileSet"));
        assert!(types_compatible("ImageSet", "ImageSet"));
        assert!(types_compatible("Mesh", "Any"));
        assert!(!types_compatible("FileSet", "StereoCalibration"));
        assert!(!types_compatible("ImageSet", "Table"));
        assert!(!types_compatible("Mesh", "ImageSet"));
    }
}
