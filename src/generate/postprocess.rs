//! Post-processing of the LLM's answers: numbered lists, `(objects),
//! instruction` commands, `Step k.` plans, each drop counted under a reason
//! (with a few examples) in [`Drops`].

use std::collections::{BTreeMap, HashMap, HashSet};

use regex::Regex;
use serde::{Deserialize, Serialize};

use super::domain::{clean_name, parse_list, split_command, Domain, Mode};
use crate::cost::{parse_step, Step, StepError};

/// Reason: a non-empty line that is not a list item.
pub const NOT_LISTED: &str = "line outside the numbered list";
/// Reason: no content.
pub const EMPTY: &str = "empty output";
/// Reason: the model stopped at max tokens.
pub const TRUNCATED: &str = "truncated output (finish_reason=length)";
/// Reason: the request failed after its retries (only with `--skip-failed`).
pub const FAILED: &str = "request failed after retries";
/// Reason: past the wanted count.
pub const BEYOND: &str = "beyond the wanted count";

/// One drop reason's count and first examples.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct DropInfo {
    /// Items dropped for this reason.
    pub count: usize,
    /// Up to three examples (`key: text`).
    pub examples: Vec<String>,
}

/// What one stage kept and dropped.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct StageReport {
    /// Items kept.
    pub kept: usize,
    /// Objects folded back into the list (flexible domains).
    pub folded_objects: usize,
    /// Requests sent / answered from the journal.
    pub requests: usize,
    /// Requests answered from the journal.
    pub replayed: usize,
    /// Drops by reason.
    pub dropped: BTreeMap<String, DropInfo>,
}

impl StageReport {
    /// Count a drop.
    pub fn drop(&mut self, reason: &str, key: &str, text: &str) {
        let d = self.dropped.entry(reason.to_string()).or_default();
        d.count += 1;
        if d.examples.len() < 3 {
            let t: String = text.chars().take(160).collect();
            d.examples.push(format!("{key}: {t}"));
        }
    }
    /// Total drops.
    pub fn total_dropped(&self) -> usize {
        self.dropped.values().map(|d| d.count).sum()
    }
    /// One line: `kept 200, dropped 13 (near-duplicate command 9, …)`.
    pub fn summary(&self) -> String {
        let mut s = format!("kept {}, dropped {}", self.kept, self.total_dropped());
        if !self.dropped.is_empty() {
            let mut v: Vec<_> = self.dropped.iter().collect();
            v.sort_by(|a, b| b.1.count.cmp(&a.1.count).then(a.0.cmp(b.0)));
            let parts: Vec<String> = v.iter().map(|(r, d)| format!("{r}: {}", d.count)).collect();
            s.push_str(&format!(" ({})", parts.join(", ")));
        }
        if self.folded_objects > 0 {
            s.push_str(&format!(
                ", {} new objects folded into the list",
                self.folded_objects
            ));
        }
        s
    }
}

/// `drops.json`: one report per stage.
pub type Drops = BTreeMap<String, StageReport>;

/// The items of a numbered (or bulleted) list; `Err(line)` for other
/// non-empty lines. Markdown emphasis and code fences are ignored.
pub fn list_items(text: &str) -> Vec<Result<String, String>> {
    let mut out = Vec::new();
    for line in text.lines() {
        let t = line.trim().replace("**", "");
        let t = t.trim();
        if t.is_empty() || t.starts_with("```") {
            continue;
        }
        let digits = t.bytes().take_while(u8::is_ascii_digit).count();
        let item = if digits > 0 {
            let r = &t[digits..];
            r.strip_prefix(['.', ')', ':'])
                .map(str::trim)
                .filter(|_| r.len() > 1)
        } else {
            t.strip_prefix(['-', '*', '•']).map(str::trim)
        };
        match item {
            Some(i) if !i.is_empty() => out.push(Ok(i.to_string())),
            _ => out.push(Err(t.to_string())),
        }
    }
    out
}

/// Lower case, letters and digits only, articles removed: near-duplicate
/// commands share this key.
pub fn normalize_command(s: &str) -> String {
    let lower = s.to_lowercase();
    let cleaned: String = lower
        .chars()
        .map(|c| if c.is_alphanumeric() { c } else { ' ' })
        .collect();
    cleaned
        .split_whitespace()
        .filter(|w| !matches!(*w, "a" | "an" | "the"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// One object with its reason and where it came from.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ObjectEntry {
    /// Name.
    pub name: String,
    /// Why a robot can pick it up.
    #[serde(default)]
    pub reason: String,
    /// `domain`, or the request key that proposed it.
    pub source: String,
}

/// The object list under construction (case-insensitive membership).
#[derive(Debug, Clone, Default)]
pub struct ObjectList {
    /// Entries in order.
    pub entries: Vec<ObjectEntry>,
    index: HashMap<String, usize>,
}

impl ObjectList {
    /// A list from entries (duplicates after the first ignored).
    pub fn from_entries(entries: Vec<ObjectEntry>) -> ObjectList {
        let mut l = ObjectList::default();
        for e in entries {
            l.push(e);
        }
        l
    }
    /// Add an entry unless present; true when added.
    pub fn push(&mut self, e: ObjectEntry) -> bool {
        let k = e.name.to_lowercase();
        if self.index.contains_key(&k) {
            return false;
        }
        self.index.insert(k, self.entries.len());
        self.entries.push(e);
        true
    }
    /// The canonical spelling of a name in the list.
    pub fn get(&self, name: &str) -> Option<&str> {
        self.index
            .get(&name.to_lowercase())
            .map(|&i| self.entries[i].name.as_str())
    }
    /// Names in order.
    pub fn names(&self) -> Vec<String> {
        self.entries.iter().map(|e| e.name.clone()).collect()
    }
    /// Number of objects.
    pub fn len(&self) -> usize {
        self.entries.len()
    }
    /// No objects.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}

/// Why a list answer's last item is not trusted.
fn items_of(text: &str, finish: Option<&str>, key: &str, rep: &mut StageReport) -> Vec<String> {
    if text.trim().is_empty() {
        rep.drop(EMPTY, key, "");
        return vec![];
    }
    let mut items = Vec::new();
    for it in list_items(text) {
        match it {
            Ok(s) => items.push(s),
            Err(line) => rep.drop(NOT_LISTED, key, &line),
        }
    }
    if finish == Some("length") {
        if let Some(last) = items.pop() {
            rep.drop(TRUNCATED, key, &last);
        }
    }
    items
}

/// Fold one objects answer into `list` (up to `want` objects in all).
pub fn take_objects(
    list: &mut ObjectList,
    text: &str,
    finish: Option<&str>,
    key: &str,
    pattern: Option<&Regex>,
    want: usize,
    rep: &mut StageReport,
) {
    for item in items_of(text, finish, key, rep) {
        let (name, reason) = match item.find([':']).or_else(|| item.find(" - ")) {
            Some(i) => {
                let sep = if item[i..].starts_with(':') { 1 } else { 3 };
                (clean_name(&item[..i]), item[i + sep..].trim().to_string())
            }
            None => (clean_name(&item), String::new()),
        };
        let name = clean_name(name.trim_matches(['\'', '"', '`']));
        if name.is_empty() {
            rep.drop("empty object name", key, &item);
        } else if list.get(&name).is_some() {
            rep.drop("object already in the list", key, &name);
        } else if pattern.is_some_and(|p| !p.is_match(&name)) {
            rep.drop("object outside the domain pattern", key, &name);
        } else if list.len() >= want {
            rep.drop(BEYOND, key, &name);
        } else {
            list.push(ObjectEntry {
                name,
                reason,
                source: key.to_string(),
            });
            rep.kept += 1;
        }
    }
}

/// A generated command.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Command {
    /// The request that produced it.
    pub key: String,
    /// Objects it names (canonical spelling).
    pub used_objects: Vec<String>,
    /// The instruction.
    pub command: String,
}

/// State of the commands stage across waves.
#[derive(Debug)]
pub struct CommandState {
    /// The object list (grows in flexible domains).
    pub objects: ObjectList,
    /// Accepted commands.
    pub commands: Vec<Command>,
    seen: HashSet<String>,
    examples: HashSet<String>,
}

impl CommandState {
    /// Start with an object list; the domain's sample commands count as seen.
    pub fn new(objects: ObjectList, domain: &Domain) -> CommandState {
        let examples = domain
            .sample_commands
            .iter()
            .filter_map(|c| split_command(c))
            .map(|(_, i)| normalize_command(&i))
            .collect();
        CommandState {
            objects,
            commands: Vec::new(),
            seen: HashSet::new(),
            examples,
        }
    }

    /// Fold one commands answer in (up to `want` commands in all).
    #[allow(clippy::too_many_arguments)]
    pub fn take(
        &mut self,
        text: &str,
        finish: Option<&str>,
        key: &str,
        domain: &Domain,
        pattern: Option<&Regex>,
        want: usize,
        rep: &mut StageReport,
    ) {
        for item in items_of(text, finish, key, rep) {
            let Some((objs, instr)) = split_command(&item) else {
                rep.drop("command not in `(objects), instruction` form", key, &item);
                continue;
            };
            if instr.is_empty() {
                rep.drop("command with empty instruction", key, &item);
                continue;
            }
            if objs.is_empty() {
                rep.drop("command with no objects", key, &item);
                continue;
            }
            let unknown: Vec<&String> = objs
                .iter()
                .filter(|o| self.objects.get(o).is_none())
                .collect();
            if let Some(bad) = pattern.and_then(|p| unknown.iter().find(|o| !p.is_match(o))) {
                rep.drop("object outside the domain pattern", key, bad);
                continue;
            }
            if !unknown.is_empty() && domain.mode == Mode::Fixed {
                rep.drop("object outside the list", key, &item);
                continue;
            }
            let norm = normalize_command(&instr);
            if self.examples.contains(&norm) {
                rep.drop("copy of a prompt example", key, &instr);
                continue;
            }
            if self.seen.contains(&norm) {
                rep.drop("near-duplicate command", key, &instr);
                continue;
            }
            if self.commands.len() >= want {
                rep.drop(BEYOND, key, &instr);
                continue;
            }
            for o in &unknown {
                self.objects.push(ObjectEntry {
                    name: (*o).clone(),
                    reason: String::new(),
                    source: key.to_string(),
                });
                rep.folded_objects += 1;
            }
            let mut used: Vec<String> = Vec::new();
            for o in &objs {
                let c = self.objects.get(o).expect("known").to_string();
                if !used.contains(&c) {
                    used.push(c);
                }
            }
            self.seen.insert(norm);
            self.commands.push(Command {
                key: key.to_string(),
                used_objects: used,
                command: instr,
            });
            rep.kept += 1;
        }
    }
}

/// A parsed steps answer.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The steps.
    pub steps: Vec<Step>,
    /// `Required Objects=` (flexible domains).
    pub required: Option<Vec<String>>,
}

/// Parse a steps answer; `Err(reason)` when the whole record must go.
pub fn parse_steps_answer(
    text: &str,
    finish: Option<&str>,
    domain: &Domain,
) -> Result<Plan, String> {
    if text.trim().is_empty() {
        return Err(EMPTY.into());
    }
    if finish == Some("length") {
        return Err(TRUNCATED.into());
    }
    let mut required = None;
    let mut steps = Vec::new();
    let mut trailing: Option<String> = None;
    for line in text.lines() {
        let t = line.trim().replace("**", "");
        let t = t.trim().trim_start_matches(['-', '*', '•']).trim();
        if t.is_empty() || t.starts_with("```") {
            continue;
        }
        let lower = t.to_ascii_lowercase();
        if lower.starts_with("required objects") {
            let rest = &t["required objects".len()..];
            let rest = rest.trim_start().trim_start_matches(['=', ':']).trim();
            required = Some(parse_list(rest));
            continue;
        }
        match parse_step(t) {
            Ok(s) => {
                if let Some(x) = trailing.take() {
                    return Err(format!("text between steps: {x:?}"));
                }
                steps.push(s)
            }
            Err(StepError::NoNumber) => {
                // Preamble or a closing remark: ignored unless steps follow.
                if !steps.is_empty() && trailing.is_none() {
                    trailing = Some(t.to_string());
                }
            }
            Err(e) => return Err(e.reason().to_string()),
        }
    }
    if steps.is_empty() {
        return Err("no steps".into());
    }
    if steps.iter().enumerate().any(|(i, s)| s.index != i + 1) {
        return Err("steps not numbered 1, 2, 3, …".into());
    }
    if let Some(s) = steps.iter().find(|s| !domain.action_allowed(&s.action)) {
        return Err(format!("action outside the allowed set ({})", s.action));
    }
    if domain.mode == Mode::Flexible {
        match &required {
            Some(r) if !r.is_empty() => {}
            _ => return Err("no `Required Objects=` line".into()),
        }
    }
    Ok(Plan { steps, required })
}

/// The reason part of an error from [`parse_steps_answer`] without its
/// per-item detail, for counting (`action outside the allowed set (SPIN)` →
/// `action outside the allowed set`).
pub fn reason_class(reason: &str) -> &str {
    match reason.find([':', '(']) {
        Some(i) if reason.starts_with("action outside") || reason.starts_with("text between") => {
            reason[..i].trim()
        }
        _ => reason,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn domain(name: &str) -> Domain {
        Domain::read(
            &Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("corpora/domains/{name}.toml")),
        )
        .unwrap()
    }

    #[test]
    fn lists_and_objects() {
        let d = domain("tabletop");
        let pat = d.pattern().unwrap();
        let mut list = ObjectList::from_entries(vec![ObjectEntry {
            name: "Red bowl".into(),
            reason: String::new(),
            source: "domain".into(),
        }]);
        let mut rep = StageReport::default();
        let text = "Here you go:\n1. Green star block: light\n2) **Blue cube** - small\n3. red bowl: again\n4. Purple cube: no\n5. Yellow bowl: ok\n6. Red cube: cut";
        take_objects(
            &mut list,
            text,
            Some("length"),
            "objects/000",
            pat.as_ref(),
            4,
            &mut rep,
        );
        assert_eq!(
            list.names(),
            vec!["Red bowl", "Green star block", "Blue cube", "Yellow bowl"]
        );
        assert_eq!(rep.kept, 3);
        assert_eq!(rep.dropped[NOT_LISTED].count, 1);
        assert_eq!(rep.dropped["object already in the list"].count, 1);
        assert_eq!(rep.dropped["object outside the domain pattern"].count, 1);
        assert_eq!(rep.dropped[TRUNCATED].count, 1);
        assert_eq!(list.entries[2].reason, "small");
    }

    #[test]
    fn commands_fixed_and_flexible() {
        let d = domain("tabletop");
        let names = ["Red bowl", "Red cube", "Green cube"];
        let list = ObjectList::from_entries(
            names
                .iter()
                .map(|n| ObjectEntry {
                    name: n.to_string(),
                    reason: String::new(),
                    source: "domain".into(),
                })
                .collect(),
        );
        let mut st = CommandState::new(list.clone(), &d);
        let mut rep = StageReport::default();
        let text = "1. (red cube, Red bowl), Put the red cube in the red bowl.\n2. (Red cube, Red bowl), put THE red cube in the red bowl!\n3. Put it down\n4. (Blue cube), Lift the blue cube.\n5. (Green cube), \n6. (Green cube), Move the green cube to the middle.";
        st.take(
            text,
            None,
            "k",
            &d,
            d.pattern().unwrap().as_ref(),
            10,
            &mut rep,
        );
        assert_eq!(st.commands.len(), 2);
        assert_eq!(st.commands[0].used_objects, vec!["Red cube", "Red bowl"]);
        assert_eq!(rep.dropped["near-duplicate command"].count, 1);
        assert_eq!(rep.dropped["object outside the list"].count, 1);
        assert_eq!(rep.dropped["command with empty instruction"].count, 1);
        assert_eq!(
            rep.dropped["command not in `(objects), instruction` form"].count,
            1
        );

        let k = domain("kitchen");
        let mut st = CommandState::new(list, &k);
        let mut rep = StageReport::default();
        st.take(
            "1. (Whisk, red cube), Whisk the cube.",
            None,
            "k",
            &k,
            None,
            10,
            &mut rep,
        );
        assert_eq!(st.commands.len(), 1);
        assert_eq!(rep.folded_objects, 1);
        assert_eq!(st.objects.get("whisk"), Some("Whisk"));
    }

    #[test]
    fn steps_answers() {
        let d = domain("tabletop");
        let ok = "Sure!\nStep 1. PICK up the RED CUBE. (ACTION: PICK | TARGET: RED CUBE)\nStep 2. PLACE it in the RED BOWL. (ACTION: PLACE | TARGET: RED BOWL)\nDone.";
        let p = parse_steps_answer(ok, Some("stop"), &d).unwrap();
        assert_eq!(p.steps.len(), 2);
        assert_eq!(p.steps[1].targets, vec!["RED BOWL"]);
        assert_eq!(parse_steps_answer("", None, &d).unwrap_err(), EMPTY);
        assert_eq!(
            parse_steps_answer(ok, Some("length"), &d).unwrap_err(),
            TRUNCATED
        );
        let no_action =
            "Step 1. PICK up the RED CUBE.\nStep 2. PLACE it. (ACTION: PLACE | TARGET: RED BOWL)";
        assert_eq!(
            parse_steps_answer(no_action, None, &d).unwrap_err(),
            StepError::NoAction.reason()
        );
        let spin = "Step 1. SPIN the cube. (ACTION: SPIN | TARGET: RED CUBE)";
        let e = parse_steps_answer(spin, None, &d).unwrap_err();
        assert_eq!(reason_class(&e), "action outside the allowed set");
        let gap = "Step 1. PICK it. (ACTION: PICK | TARGET: RED CUBE)\nStep 3. PLACE it. (ACTION: PLACE | TARGET: RED BOWL)";
        assert!(parse_steps_answer(gap, None, &d).is_err());
        let k = domain("kitchen");
        let flex = "Required Objects= ['Cloth', 'Sink']\nStep 1. PICK up a cloth. (ACTION: Pick | TARGET: Cloth)";
        let p = parse_steps_answer(flex, None, &k).unwrap();
        assert_eq!(p.required.unwrap(), vec!["Cloth", "Sink"]);
        let e = parse_steps_answer(
            "Step 1. PICK up a cloth. (ACTION: Pick | TARGET: Cloth)",
            None,
            &k,
        )
        .unwrap_err();
        assert!(e.contains("Required Objects"));
    }
}
