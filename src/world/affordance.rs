//! The tabletop's affordances for grounded decoding: which objects the
//! step being written can legally act on.
//!
//! The finished lines of the plan so far are executed on the table; the
//! line being written is read against the step format of the study (as the
//! reference plans write it):
//!
//! - `Step k. PICK up the …`: a loose object that is not a bowl and has
//!   nothing on top of it (nothing, while the gripper is full: that step
//!   is illegal whatever it names, and the judge will say so);
//! - `… (ACTION: PICK | TARGET: …`: the object the step's text picked;
//! - `Step k. PLACE the …`: the held object;
//! - then `in the …` a bowl (or a region: only a mention that has begun
//!   with a bowl's first word is held to bowls), `on top of the …` an
//!   object other than the held one that is not a bowl and is clear,
//!   `next to the …` any object but the held one; the same in the target.
//!
//! Anything else (another format, a plan already illegal) gets no
//! opinion, and decoding falls back to the table-only grounding.

use std::sync::Arc;

use crate::cost::parse_plan;
use crate::lm::grounding::{Affordance, Mention};
use crate::world::{table_objects, Obj, World};

/// The affordances of one table.
#[derive(Debug, Clone)]
pub struct TableAffordance {
    table: Vec<Obj>,
}

/// The affordances of a prompt's table, when every object is a tabletop
/// object.
pub fn for_table(names: &[String]) -> Option<Arc<dyn Affordance>> {
    let table = table_objects(names)?;
    Some(Arc::new(TableAffordance { table }))
}

/// `rest` after `prefix` (ASCII case-insensitive), when the mention that
/// follows is still words: its lowercase words.
fn words_after(rest: &str, prefix: &str) -> Option<Vec<String>> {
    let head = rest.get(..prefix.len())?;
    if !head.eq_ignore_ascii_case(prefix) {
        return None;
    }
    let said = &rest[prefix.len()..];
    if !said.is_empty() && !said.starts_with(' ') {
        return None;
    }
    if !said.chars().all(|c| c.is_ascii_alphabetic() || c == ' ') {
        return None;
    }
    Some(
        said.split_whitespace()
            .map(str::to_ascii_lowercase)
            .collect(),
    )
}

/// The object a step's text names right after `prefix`, and what follows.
fn named_after<'a>(rest: &'a str, prefix: &str, table: &[Obj]) -> Option<(Obj, &'a str)> {
    let head = rest.get(..prefix.len())?;
    if !head.eq_ignore_ascii_case(prefix) {
        return None;
    }
    let tail = &rest[prefix.len()..];
    // the longest table name the text starts with
    table
        .iter()
        .filter_map(|o| {
            let n = o.lower();
            let t = tail.get(..n.len())?;
            t.eq_ignore_ascii_case(&n).then(|| (*o, &tail[n.len()..]))
        })
        .max_by_key(|(o, _)| o.lower().len())
}

impl TableAffordance {
    fn indices(&self, pred: impl Fn(usize, &Obj) -> bool) -> Vec<usize> {
        self.table
            .iter()
            .enumerate()
            .filter(|(i, o)| pred(*i, o))
            .map(|(i, _)| i)
            .collect()
    }

    /// Where the held object may go, by the words after `PLACE the X `
    /// (or `TARGET: `): the mention that follows them.
    fn place_target(&self, w: &World, held: usize, rest: &str) -> Option<Mention> {
        let clear_solid = |i: usize, o: &Obj| i != held && !o.is_bowl() && w.on_top_of(i).is_none();
        for (prefix, object_only) in [
            ("on top of the", true),
            ("next to the", true),
            ("in the", false),
        ] {
            if let Some(said) = words_after(rest, prefix) {
                let allowed = match prefix {
                    "on top of the" => self.indices(clear_solid),
                    "next to the" => self.indices(|i, _| i != held),
                    _ => self.indices(|_, o| o.is_bowl()),
                };
                return Some(Mention {
                    allowed,
                    said,
                    object_only,
                });
            }
        }
        None
    }
}

impl Affordance for TableAffordance {
    fn mention(&self, generated: &str) -> Option<Mention> {
        let (done, line) = match generated.rfind('\n') {
            Some(i) => (&generated[..i], &generated[i + 1..]),
            None => ("", generated),
        };
        let (steps, bad) = parse_plan(done);
        if !bad.is_empty() {
            return None;
        }
        let mut w = World::new(&self.table);
        w.run(&steps).ok()?;
        // `Step k. ` then the step's words
        let l = line.trim_start();
        let head = l.get(..4)?;
        if !head.eq_ignore_ascii_case("step") {
            return None;
        }
        let r = l[4..].trim_start();
        let digits = r.bytes().take_while(u8::is_ascii_digit).count();
        if digits == 0 {
            return None;
        }
        let r = r[digits..].strip_prefix('.')?.trim_start();
        // PICK: what can be picked, then the same object as the target.
        if let Some(said) = words_after(r, "pick up the") {
            w.holding.is_none().then_some(())?;
            let allowed = self.indices(|i, o| !o.is_bowl() && w.on_top_of(i).is_none());
            return Some(Mention {
                allowed,
                said,
                object_only: true,
            });
        }
        if let Some((o, tail)) = named_after(r, "pick up the ", &self.table) {
            let said = words_after(tail, ". (action: pick | target:")?;
            return Some(Mention {
                allowed: vec![w.index(o)?],
                said,
                object_only: true,
            });
        }
        // PLACE: the held object, then where it may go.
        let held = w.holding?;
        let Some((o, tail)) = named_after(r, "place the ", &self.table) else {
            // the held object's name, not yet whole
            return words_after(r, "place the").map(|said| Mention {
                allowed: vec![held],
                said,
                object_only: true,
            });
        };
        if w.index(o) != Some(held) {
            return None;
        }
        let tail = tail.trim_start();
        if let Some(m) = self.place_target(&w, held, tail) {
            return Some(m);
        }
        // the target part: after `(ACTION: PLACE | TARGET: `
        let at = tail
            .to_ascii_lowercase()
            .find("(action: place | target: ")?;
        let target = &tail[at + "(action: place | target: ".len()..];
        if let Some(m) = self.place_target(&w, held, target) {
            return Some(m);
        }
        // a bowl named alone (`TARGET: RED BOWL`) or a region
        let said = words_after(&format!("x {target}"), "x")?;
        Some(Mention {
            allowed: self.indices(|_, o| o.is_bowl()),
            said,
            object_only: false,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> Vec<String> {
        ["Red cube", "Blue bowl", "Red star block", "Green cube"]
            .iter()
            .map(|s| s.to_string())
            .collect()
    }

    fn m(generated: &str) -> Option<(Vec<usize>, Vec<String>, bool)> {
        for_table(&table())
            .unwrap()
            .mention(generated)
            .map(|m| (m.allowed, m.said, m.object_only))
    }

    #[test]
    fn pick_names_what_can_be_picked_and_place_the_held_object() {
        // no bowl picked
        assert_eq!(
            m("Step 1. PICK up the"),
            Some((vec![0, 2, 3], vec![], true))
        );
        assert_eq!(
            m("Step 1. PICK up the RED"),
            Some((vec![0, 2, 3], vec!["red".into()], true))
        );
        // the target repeats the picked object
        assert_eq!(
            m("Step 1. PICK up the RED CUBE. (ACTION: PICK | TARGET:"),
            Some((vec![0], vec![], true))
        );
        let one = "Step 1. PICK up the RED CUBE. (ACTION: PICK | TARGET: RED CUBE)\n";
        assert_eq!(
            m(&format!("{one}Step 2. PLACE the")),
            Some((vec![0], vec![], true))
        );
        // not on itself, and only into a bowl once a bowl's word is said
        assert_eq!(
            m(&format!("{one}Step 2. PLACE the red cube on top of the")),
            Some((vec![2, 3], vec![], true))
        );
        assert_eq!(
            m(&format!(
                "{one}Step 2. PLACE the red cube next to the GREEN"
            )),
            Some((vec![1, 2, 3], vec!["green".into()], true))
        );
        assert_eq!(
            m(&format!("{one}Step 2. PLACE the red cube in the")),
            Some((vec![1], vec![], false))
        );
        assert_eq!(
            m(&format!(
                "{one}Step 2. PLACE the red cube on top of the GREEN CUBE. (ACTION: PLACE | TARGET: ON TOP OF THE"
            )),
            Some((vec![2, 3], vec![], true))
        );
        // a covered object cannot be picked; a finished mention has no opinion
        let two = format!(
            "{one}Step 2. PLACE the red cube on top of the GREEN CUBE. (ACTION: PLACE | TARGET: ON TOP OF THE GREEN CUBE)\n"
        );
        assert_eq!(
            m(&format!("{two}Step 3. PICK up the")),
            Some((vec![0, 2], vec![], true))
        );
        assert_eq!(m(&format!("{two}Step 3. PICK up the red cube.")), None);
        // an illegal plan so far, or another format: no opinion
        assert_eq!(m("Step 1. PLACE the"), None);
        assert_eq!(m("First, pick up the"), None);
        assert!(for_table(&["Purple thing".to_string()]).is_none());
    }
}
