//! Prompt templates (minijinja): `objects`, `commands`, `steps_fixed`,
//! `steps_flexible`.
//!
//! Each is a `.j2` file under `corpora/prompts/`. They are looked up in
//! order: `--templates DIR`; `prompts/` beside the domain file's folder
//! (`corpora/domains/x.toml` → `corpora/prompts/`); the copies embedded in
//! the binary. Undefined variables are errors, so a typo in an edited
//! template fails loudly instead of producing a silently empty section.

use std::path::{Path, PathBuf};

use minijinja::{Environment, UndefinedBehavior, Value};
use serde::Serialize;

use crate::error::{Error, Result};

/// The template names.
pub const NAMES: [&str; 4] = ["objects", "commands", "steps_fixed", "steps_flexible"];

const EMBEDDED: [(&str, &str); 4] = [
    ("objects", include_str!("../../corpora/prompts/objects.j2")),
    (
        "commands",
        include_str!("../../corpora/prompts/commands.j2"),
    ),
    (
        "steps_fixed",
        include_str!("../../corpora/prompts/steps_fixed.j2"),
    ),
    (
        "steps_flexible",
        include_str!("../../corpora/prompts/steps_flexible.j2"),
    ),
];

/// The loaded templates.
pub struct Templates {
    env: Environment<'static>,
    /// Where each template came from (a path, or `embedded`).
    pub sources: Vec<(String, String)>,
}

impl std::fmt::Debug for Templates {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Templates")
            .field("sources", &self.sources)
            .finish()
    }
}

fn pylist(v: Value) -> std::result::Result<String, minijinja::Error> {
    if v.is_undefined() {
        return Err(minijinja::Error::new(
            minijinja::ErrorKind::UndefinedError,
            "pylist of an undefined value",
        ));
    }
    let mut items = Vec::new();
    for x in v.try_iter()? {
        items.push(
            x.as_str()
                .map(str::to_string)
                .unwrap_or_else(|| x.to_string()),
        );
    }
    Ok(crate::cost::python_list(&items))
}

impl Templates {
    /// Load the templates: `dir` (every file must exist), else `prompts/`
    /// beside the domain file's folder where a file exists there, else the
    /// embedded defaults.
    pub fn load(dir: Option<&Path>, domain_file: Option<&Path>) -> Result<Templates> {
        let mut env = Environment::new();
        env.set_undefined_behavior(UndefinedBehavior::Strict);
        env.set_trim_blocks(false);
        env.set_keep_trailing_newline(true);
        env.add_filter("pylist", pylist);
        let beside: Option<PathBuf> = domain_file
            .and_then(Path::parent)
            .and_then(Path::parent)
            .map(|p| p.join("prompts"));
        let mut sources = Vec::new();
        for (name, embedded) in EMBEDDED {
            let file = format!("{name}.j2");
            let (text, src) = if let Some(d) = dir {
                let p = d.join(&file);
                let t = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
                (t, p.display().to_string())
            } else if let Some(p) = beside
                .as_ref()
                .map(|b| b.join(&file))
                .filter(|p| p.is_file())
            {
                let t = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
                (t, p.display().to_string())
            } else {
                (embedded.to_string(), "embedded".to_string())
            };
            env.add_template_owned(name.to_string(), text)
                .map_err(|e| Error::Usage(format!("template {src}: {e:#}")))?;
            sources.push((name.to_string(), src));
        }
        Ok(Templates { env, sources })
    }

    /// Fill template `name` with `ctx`.
    pub fn render<S: Serialize>(&self, name: &str, ctx: &S) -> Result<String> {
        let src = self
            .sources
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, s)| s.as_str())
            .unwrap_or("?");
        let t = self
            .env
            .get_template(name)
            .map_err(|e| Error::Other(format!("template {name}: {e}")))?;
        t.render(Value::from_serialize(ctx))
            .map_err(|e| Error::Usage(format!("template {src}: {e:#}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strict_undefined_and_pylist() {
        let d = tempfile::tempdir().unwrap();
        for n in NAMES {
            std::fs::write(d.path().join(format!("{n}.j2")), "{{ objects | pylist }}").unwrap();
        }
        let t = Templates::load(Some(d.path()), None).unwrap();
        let out = t
            .render(
                "objects",
                &serde_json::json!({"objects": ["Red bowl", "Green cube"]}),
            )
            .unwrap();
        assert_eq!(out, "['Red bowl', 'Green cube']");
        let e = t.render("objects", &serde_json::json!({})).unwrap_err();
        assert!(e.to_string().contains("objects.j2"), "{e}");
    }
}
