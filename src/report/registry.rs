//! The corpus registry (`corpora/registry.toml`): one entry per reference
//! corpus with its table label, group, reader spec relative to a data root,
//! source, license, citation and notes.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::corpus::CorpusSpec;
use crate::error::{Error, Location, Result};

/// One registered corpus.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq)]
pub struct Entry {
    /// Short id (file names, `--against`).
    pub id: String,
    /// Label in the tables (`Lima`, `RT1`, `LT(sim)`, ...).
    pub label: String,
    /// `LLM`, `robotics` or `COST`.
    pub group: String,
    /// Reader spec relative to the data root: `PATH[,PATH...][#FIELD]`.
    pub spec: String,
    /// Where the data comes from.
    pub source: String,
    /// Its license.
    pub license: String,
    /// How to cite it.
    pub citation: String,
    /// What is partial or special about the copy.
    #[serde(default)]
    pub note: String,
}

#[derive(Debug, Deserialize)]
struct File {
    corpus: Vec<Entry>,
}

/// The registry.
#[derive(Debug, Clone)]
pub struct Registry {
    /// Entries in table order.
    pub entries: Vec<Entry>,
}

/// The committed registry file.
pub fn default_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("corpora/registry.toml")
}

impl Registry {
    /// Read a registry file.
    pub fn load(path: &Path) -> Result<Registry> {
        let text = crate::io::read_utf8(path)?;
        let f: File = toml::from_str(&text).map_err(|e| {
            let line = e.span().map(|s| crate::io::line_at(&text, s.start));
            let loc = Location {
                line,
                ..Location::file(path)
            };
            Error::input(loc, e.message().to_string())
        })?;
        let mut seen = std::collections::HashSet::new();
        for e in &f.corpus {
            if !seen.insert(e.id.clone()) {
                return Err(Error::input(
                    Location::file(path).with_field(Some("id")),
                    format!("duplicate corpus id `{}`", e.id),
                ));
            }
        }
        Ok(Registry { entries: f.corpus })
    }

    /// Find an entry by id.
    pub fn get(&self, id: &str) -> Option<&Entry> {
        self.entries.iter().find(|e| e.id == id)
    }
}

impl Entry {
    /// The corpus spec under a data root, named by the id.
    pub fn resolve(&self, root: &Path) -> Result<CorpusSpec> {
        let (paths, field) = match self.spec.rsplit_once('#') {
            Some((p, f)) => (p, Some(f.to_string())),
            None => (self.spec.as_str(), None),
        };
        Ok(CorpusSpec {
            name: self.id.clone(),
            paths: paths
                .split(',')
                .filter(|p| !p.is_empty())
                .map(|p| root.join(p))
                .collect(),
            field,
        })
    }

    /// Why the corpus cannot be read under `root`, if it cannot.
    pub fn missing(&self, root: &Path) -> Option<String> {
        let spec = self.resolve(root).ok()?;
        let absent: Vec<String> = spec
            .paths
            .iter()
            .filter(|p| !p.is_file())
            .map(|p| p.display().to_string())
            .collect();
        (!absent.is_empty()).then(|| format!("not found: {}", absent.join(", ")))
    }
}
