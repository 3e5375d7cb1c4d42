//! The domain file (TOML): what the robot is, which objects it may handle,
//! sample objects, commands and steps for the prompts, counts and limits.
//!
//! Every mistake is reported with the file, the line (for TOML syntax and
//! unknown keys) and the field.

use std::path::{Path, PathBuf};

use regex::Regex;
use serde::{Deserialize, Serialize};

use crate::cost::parse_step;
use crate::error::{Error, Location, Result};

/// How the steps stage treats the objects of a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The objects in front of the robot are given in the prompt; commands
    /// that name objects outside the list are dropped (tabletop).
    #[default]
    Fixed,
    /// The LLM also answers `Required Objects=`; new objects are folded back
    /// into the list (kitchen).
    Flexible,
}

/// A sample object with why a robot can pick it up.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SampleObject {
    /// Object name as it should appear in the dataset (`Red square block`).
    pub name: String,
    /// Why it fits the domain.
    pub description: String,
}

/// A sample plan for the steps prompts.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SampleSteps {
    /// Objects in front of the robot.
    pub objects: Vec<String>,
    /// The command.
    pub command: String,
    /// The objects the plan needs (flexible domains; default: `objects`).
    #[serde(default)]
    pub required_objects: Vec<String>,
    /// `Step k. … (ACTION: … | TARGET: …)` lines.
    pub steps: Vec<String>,
}

/// Extra notes per prompt.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Notes {
    /// Notes of the objects prompt.
    #[serde(default)]
    pub objects: Vec<String>,
    /// Notes of the commands prompt.
    #[serde(default)]
    pub commands: Vec<String>,
    /// Notes of the steps prompts.
    #[serde(default)]
    pub steps: Vec<String>,
}

/// How much to generate.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Counts {
    /// Objects wanted in the list (the sample objects count).
    pub objects: usize,
    /// Commands wanted.
    pub commands: usize,
}

/// Model settings the flags may override.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LlmSettings {
    /// Model name.
    pub model: Option<String>,
    /// Sampling temperature.
    pub temperature: Option<f32>,
    /// Most completion tokens per request.
    pub max_tokens: Option<u32>,
    /// Requests per minute.
    pub rpm: Option<u32>,
}

/// A domain file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Domain {
    /// Domain name (`tabletop`).
    pub name: String,
    /// The dataset's `place` (default: the name).
    #[serde(default)]
    pub place: String,
    /// `fixed` or `flexible`.
    #[serde(default)]
    pub mode: Mode,
    /// The situation paragraph of every prompt.
    pub situation: String,
    /// What the robot is and can do.
    pub robot: String,
    /// Conditions every object must meet.
    #[serde(default)]
    pub object_conditions: Vec<String>,
    /// Optional regex every object name must match (objects that do not are
    /// dropped, reason `object outside the domain pattern`).
    #[serde(default)]
    pub object_pattern: Option<String>,
    /// Sample objects: the prompt's example, and the start of the list.
    pub sample_objects: Vec<SampleObject>,
    /// Sample commands, `(<objects>), <instruction>`.
    pub sample_commands: Vec<String>,
    /// Sample plans.
    pub sample_steps: Vec<SampleSteps>,
    /// Notes per prompt.
    #[serde(default)]
    pub notes: Notes,
    /// Counts.
    pub counts: Counts,
    /// Objects sampled into each commands prompt.
    #[serde(default = "default_objects_per_prompt")]
    pub objects_per_prompt: usize,
    /// Commands asked for per request.
    #[serde(default = "default_commands_per_request")]
    pub commands_per_request: usize,
    /// Most commands requests sent at once (a wave; results merge in order).
    #[serde(default = "default_wave")]
    pub wave: usize,
    /// Allowed actions (case-insensitive); empty: any.
    #[serde(default)]
    pub allowed_actions: Vec<String>,
    /// Distractor counts drawn from for `objects_on_table` (default 1 or 3).
    #[serde(default = "default_distractors")]
    pub distractors: Vec<usize>,
    /// Optional system message of every request.
    #[serde(default)]
    pub system: Option<String>,
    /// Model settings.
    #[serde(default)]
    pub llm: LlmSettings,
    /// Where the file was read from (not in the file).
    #[serde(skip)]
    pub path: PathBuf,
}

fn default_objects_per_prompt() -> usize {
    5
}
fn default_commands_per_request() -> usize {
    20
}
fn default_wave() -> usize {
    8
}
fn default_distractors() -> Vec<usize> {
    vec![1, 3]
}

/// Split a command line `(<objects>), <instruction>` into its objects and
/// instruction. Brackets `[ ]` are accepted as well as parentheses; object
/// names lose surrounding quotes.
pub fn split_command(s: &str) -> Option<(Vec<String>, String)> {
    let s = s.trim();
    let (open, close) = match s.chars().next()? {
        '(' => ('(', ')'),
        '[' => ('[', ']'),
        _ => return None,
    };
    let _ = open;
    let end = s.find(close)?;
    let objects = parse_list(&s[1..end]);
    let rest = s[end + 1..].trim_start();
    let rest = rest
        .strip_prefix([',', ':', '-', '–'])
        .unwrap_or(rest)
        .trim();
    let rest = rest.trim_matches('"').trim();
    Some((objects, rest.to_string()))
}

/// Parse `A, B` or `['A', 'B']` into names (quotes and brackets removed).
pub fn parse_list(s: &str) -> Vec<String> {
    let s = s.trim();
    let s = s.strip_prefix('[').unwrap_or(s);
    let s = s.strip_suffix(']').unwrap_or(s);
    s.split(',')
        .map(|x| clean_name(x.trim().trim_matches(['\'', '"', '`'])))
        .filter(|x| !x.is_empty())
        .collect()
}

/// Trim, collapse inner whitespace and drop a final period of an object name.
pub fn clean_name(s: &str) -> String {
    let s = s.trim().trim_end_matches('.');
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

impl Domain {
    /// Read and validate a domain file.
    pub fn read(path: &Path) -> Result<Domain> {
        let text = crate::io::read_utf8(path)?;
        Self::parse(&text, path)
    }

    /// Parse and validate domain TOML text (`path` names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<Domain> {
        let loc = Location::file(path);
        let mut d: Domain = toml::from_str(text).map_err(|e| {
            let line = e.span().map(|sp| crate::io::line_at(text, sp.start));
            let l = match line {
                Some(n) => loc.at_line(n),
                None => loc.clone(),
            };
            Error::input(l, format!("domain file: {}", e.message()))
        })?;
        d.path = path.to_path_buf();
        if d.place.trim().is_empty() {
            d.place = d.name.clone();
        }
        d.validate()?;
        Ok(d)
    }

    fn err(&self, field: &str, msg: impl Into<String>) -> Error {
        Error::input(Location::file(&self.path).with_field(Some(field)), msg)
    }

    /// The compiled object pattern, if any.
    pub fn pattern(&self) -> Result<Option<Regex>> {
        match &self.object_pattern {
            None => Ok(None),
            Some(p) => Regex::new(p)
                .map(Some)
                .map_err(|e| self.err("object_pattern", format!("not a regex: {e}"))),
        }
    }

    /// Whether an action is allowed (case-insensitive; any when the list is empty).
    pub fn action_allowed(&self, action: &str) -> bool {
        self.allowed_actions.is_empty()
            || self
                .allowed_actions
                .iter()
                .any(|a| a.eq_ignore_ascii_case(action.trim()))
    }

    fn validate(&self) -> Result<()> {
        if self.name.trim().is_empty() {
            return Err(self.err("name", "must not be empty"));
        }
        for (f, v) in [("situation", &self.situation), ("robot", &self.robot)] {
            if v.trim().is_empty() {
                return Err(self.err(f, "must not be empty"));
            }
        }
        for (f, v) in [
            ("objects_per_prompt", self.objects_per_prompt),
            ("commands_per_request", self.commands_per_request),
            ("wave", self.wave),
            ("counts.commands", self.counts.commands),
        ] {
            if v == 0 {
                return Err(self.err(f, "must be at least 1"));
            }
        }
        if self.distractors.is_empty() {
            return Err(self.err("distractors", "must list at least one count"));
        }
        if self.sample_objects.is_empty() {
            return Err(self.err("sample_objects", "needs at least one object"));
        }
        let pat = self.pattern()?;
        for (i, o) in self.sample_objects.iter().enumerate() {
            let f = format!("sample_objects[{i}].name");
            if clean_name(&o.name).is_empty() {
                return Err(self.err(&f, "empty object name"));
            }
            if let Some(p) = &pat {
                if !p.is_match(&clean_name(&o.name)) {
                    return Err(self.err(&f, format!("{:?} does not match object_pattern", o.name)));
                }
            }
        }
        if self.sample_commands.is_empty() {
            return Err(self.err("sample_commands", "needs at least one command"));
        }
        for (i, c) in self.sample_commands.iter().enumerate() {
            match split_command(c) {
                Some((objs, instr)) if !objs.is_empty() && !instr.is_empty() => {}
                _ => {
                    return Err(self.err(
                        &format!("sample_commands[{i}]"),
                        format!("expected `(<objects>), <instruction>`, got {c:?}"),
                    ))
                }
            }
        }
        if self.sample_steps.is_empty() {
            return Err(self.err("sample_steps", "needs at least one plan"));
        }
        for (i, s) in self.sample_steps.iter().enumerate() {
            if s.command.trim().is_empty() {
                return Err(self.err(&format!("sample_steps[{i}].command"), "empty"));
            }
            if s.steps.is_empty() {
                return Err(self.err(&format!("sample_steps[{i}].steps"), "no steps"));
            }
            for (j, line) in s.steps.iter().enumerate() {
                let f = format!("sample_steps[{i}].steps[{j}]");
                let st = parse_step(line)
                    .map_err(|e| self.err(&f, format!("{}: {line:?}", e.reason())))?;
                if !self.action_allowed(&st.action) {
                    return Err(self.err(
                        &f,
                        format!("action {:?} is not in allowed_actions", st.action),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The sample objects' names, cleaned.
    pub fn sample_object_names(&self) -> Vec<String> {
        self.sample_objects
            .iter()
            .map(|o| clean_name(&o.name))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_commands() {
        let (o, i) =
            split_command("(Red bowl, 'Red cube'), Put the red cube in the red bowl.").unwrap();
        assert_eq!(o, vec!["Red bowl", "Red cube"]);
        assert_eq!(i, "Put the red cube in the red bowl.");
        let (o, i) = split_command("[Knife, Bread] - Slice the bread").unwrap();
        assert_eq!(o, vec!["Knife", "Bread"]);
        assert_eq!(i, "Slice the bread");
        assert!(split_command("Put the cube in the bowl").is_none());
        assert_eq!(parse_list("['A b', \"C\"]"), vec!["A b", "C"]);
    }

    #[test]
    fn shipped_domains_parse() {
        for f in ["tabletop", "kitchen"] {
            let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("corpora/domains/{f}.toml"));
            let d = Domain::read(&p).unwrap();
            assert_eq!(d.name, f);
        }
    }

    #[test]
    fn errors_name_line_and_field() {
        let p = Path::new("d.toml");
        let e = Domain::parse("name = \"x\"\nbogus = 1\n", p).unwrap_err();
        let m = e.to_string();
        assert!(m.starts_with("d.toml:"), "{m}");
        assert!(m.contains("bogus") || m.contains("unknown"), "{m}");
        let base = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("corpora/domains/tabletop.toml"),
        )
        .unwrap();
        let bad = base.replace("(ACTION: PICK |", "(ACTION: SPIN |");
        let e = Domain::parse(&bad, p).unwrap_err().to_string();
        assert!(e.contains("sample_steps[") && e.contains("SPIN"), "{e}");
    }
}
