//! The symbolic tabletop world: a judge for tabletop plans.
//!
//! The study's tabletop domain — coloured blocks of several shapes, cubes and
//! bowls, pick-and-place only — as a state that plans execute on:
//! [`objects`] (what is on the table), [`state`] (locations, the gripper,
//! `PICK`/`PLACE`, the first illegal step), [`task`] (command families: goal
//! predicates and a reference planner), [`phrasing`] (how commands are worded
//! and parsed back to goals), [`generate`] (the COST train/test dataset with
//! plans proven by execution) and [`evaluate`] (scoring any planner's raw
//! output), with [`affordance`] (what a step may legally act on, for
//! grounded decoding). [`OracleGenerator`] serves the reference planner behind the
//! [`Generator`] seam (wiring and load tests of `serve`).

pub mod affordance;
pub mod evaluate;
pub mod generate;
pub mod objects;
pub mod phrasing;
pub mod state;
pub mod task;

use crate::cost::Step;
use crate::error::Result;
use crate::lm::{FinishReason, Generation, Generator, Sampling};

pub use objects::{Colour, Kind, Obj, Shape};
pub use state::{Illegal, Pos, Region, StepFailure, Target, World};
pub use task::{Family, Selector, Task};

pub use crate::cost::{parse_prompt, parse_python_list};

/// A trained planner folder as a [`Generator`] whose grounded decoding
/// also follows the tabletop's affordances ([`affordance`]) on tabletop
/// prompts, and which lists a tabletop prompt's objects in the canonical
/// order the world's datasets use ([`canonical_table`]) before the model
/// reads it.
pub fn load_planner(dir: &std::path::Path) -> Result<Box<dyn Generator>> {
    let mut p = crate::lm::sample::Planner::load(dir)?;
    p.affordances = Some(affordance::for_table);
    p.table_order = Some(canonical_table);
    Ok(Box::new(p))
}

/// A tabletop objects list in the world's canonical order
/// ([`objects::canonical_order`]), each name kept as written; `None` when
/// the list is not a tabletop ([`table_objects`]).
pub fn canonical_table(names: &[String]) -> Option<Vec<String>> {
    let objs = table_objects(names)?;
    let mut pairs: Vec<(Obj, &String)> = objs.into_iter().zip(names).collect();
    pairs.sort_by_key(|(o, _)| o.table_key());
    Some(pairs.into_iter().map(|(_, n)| n.clone()).collect())
}

/// The objects of a table, when every name is a tabletop object and none
/// repeats.
pub fn table_objects(names: &[String]) -> Option<Vec<Obj>> {
    let mut v: Vec<Obj> = Vec::with_capacity(names.len());
    for n in names {
        let o = Obj::parse(n)?;
        if v.contains(&o) {
            return None;
        }
        v.push(o);
    }
    Some(v)
}

/// The world's reading of a command on a table: its task, phrasing and
/// reference plan.
#[derive(Debug, Clone)]
pub struct Reading {
    /// The objects on the table.
    pub table: Vec<Obj>,
    /// The task.
    pub task: Task,
    /// The phrasing id (`family/frame/verb`).
    pub phrasing: &'static str,
    /// The reference plan.
    pub plan: Vec<Step>,
}

/// Read a command on a table (`None` when an object is not a tabletop
/// object, no phrasing matches, or the task does not apply to the table).
pub fn read_command(objects: &[String], command: &str, family: Option<Family>) -> Option<Reading> {
    let table = table_objects(objects)?;
    let (task, p) = phrasing::parse_command(command, family)?;
    let plan = task.plan(&table)?;
    Some(Reading {
        table,
        task,
        phrasing: p.id.as_str(),
        plan,
    })
}

/// The world's reference planner as a [`Generator`]: it reads the prompt's
/// objects and command and answers the reference plan (an empty completion
/// when the world cannot read the prompt). Tokens are counted as
/// whitespace-separated words.
#[derive(Debug, Clone, Default)]
pub struct OracleGenerator;

impl Generator for OracleGenerator {
    fn generate(&self, prompts: &[String], sampling: &Sampling) -> Result<Vec<Generation>> {
        Ok(prompts
            .iter()
            .map(|p| {
                let text = parse_prompt(p)
                    .and_then(|(o, c)| read_command(&o, &c, None))
                    .map(|r| r.plan.iter().map(Step::line).collect::<Vec<_>>().join("\n"))
                    .unwrap_or_default();
                // Keep the first max_new_tokens words, layout intact.
                let cut = text
                    .split_whitespace()
                    .nth(sampling.max_new_tokens)
                    .map(|w| w.as_ptr() as usize - text.as_ptr() as usize);
                let (text, finish) = match cut {
                    Some(at) => (text[..at].trim_end().to_string(), FinishReason::Length),
                    None => (text, FinishReason::Stop),
                };
                Generation {
                    completion_tokens: text.split_whitespace().count(),
                    prompt_tokens: p.split_whitespace().count(),
                    text,
                    finish_reason: finish,
                }
            })
            .collect())
    }

    fn count_tokens(&self, text: &str) -> Result<usize> {
        Ok(text.split_whitespace().count())
    }

    fn context_len(&self) -> usize {
        4096
    }
}

#[cfg(test)]
mod tests;
