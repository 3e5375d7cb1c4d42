//! Every family: the reference plan reaches the goal, an alternative legal
//! plan that reaches it passes, and perturbed plans fail with the right reason.

use std::collections::{BTreeMap, BTreeSet, HashSet};

use super::generate::{generate, parse_weight, Options};
use super::phrasing::{all_phrasings, parse_command};
use super::state::{pick_step, place_step};
use super::*;
use crate::cost::{parse_plan, Step};

use Colour::{Blue, Green, Red, Yellow};
use Shape::{Circle, Moon, Semicircle, Square, Star};

fn b(c: Colour, s: Shape) -> Obj {
    Obj::block(c, s)
}

/// PICK/PLACE pairs.
fn moves(m: &[(Obj, Target)]) -> Vec<Step> {
    let mut v = Vec::new();
    for (o, t) in m {
        v.push(pick_step(v.len() + 1, *o));
        v.push(place_step(v.len() + 1, *o, *t));
    }
    v
}

fn outcome(task: &Task, table: &[Obj], steps: &[Step]) -> Result<(), String> {
    let mut w = World::new(table);
    w.run(steps).map_err(|e| format!("illegal {e}"))?;
    task.check(&w)
}

fn reference_ok(task: &Task, table: &[Obj]) {
    let plan = task.plan(table).expect("reference plan");
    assert!(!plan.is_empty());
    assert_eq!(outcome(task, table, &plan), Ok(()), "{task:?}");
}

fn fails_with(task: &Task, table: &[Obj], m: &[(Obj, Target)], want: &str) {
    match outcome(task, table, &moves(m)) {
        Ok(()) => panic!("{task:?}: {m:?} should fail"),
        Err(e) => assert!(e.contains(want), "{task:?}: got {e:?}, want {want:?}"),
    }
}

fn passes(task: &Task, table: &[Obj], m: &[(Obj, Target)]) {
    assert_eq!(outcome(task, table, &moves(m)), Ok(()), "{task:?}: {m:?}");
}

use Target::{In, NextTo, On, Region as R, RowStart};

#[test]
fn same_colour_bowls() {
    let t = [
        b(Red, Star),
        Obj::bowl(Blue),
        Obj::bowl(Red),
        b(Blue, Moon),
        Obj::cube(Green),
        b(Yellow, Star),
    ];
    let task = Task::SameColourBowls {
        sel: Selector::Blocks,
    };
    reference_ok(&task, &t);
    passes(
        &task,
        &t,
        &[
            (b(Blue, Moon), In(Obj::bowl(Blue))),
            (b(Red, Star), In(Obj::bowl(Red))),
        ],
    );
    fails_with(
        &task,
        &t,
        &[
            (b(Red, Star), In(Obj::bowl(Blue))),
            (b(Blue, Moon), In(Obj::bowl(Blue))),
        ],
        "the red star block is not in the red bowl",
    );
    fails_with(
        &task,
        &t,
        &[
            (b(Red, Star), In(Obj::bowl(Red))),
            (b(Blue, Moon), In(Obj::bowl(Blue))),
            (Obj::cube(Green), R(Region::Middle)),
        ],
        "moved the green cube",
    );
    // The yellow star has no bowl: not involved, so moving it fails too.
    fails_with(
        &task,
        &t,
        &[
            (b(Red, Star), In(Obj::bowl(Red))),
            (b(Blue, Moon), In(Obj::bowl(Blue))),
            (b(Yellow, Star), In(Obj::bowl(Red))),
        ],
        "moved the yellow star block",
    );
    let stars = Task::SameColourBowls {
        sel: Selector::Shape(Star),
    };
    assert_eq!(
        stars.involved(&t).unwrap(),
        vec![b(Red, Star), Obj::bowl(Red)]
    );
}

#[test]
fn all_into_bowl() {
    let t = [b(Red, Star), b(Blue, Star), b(Red, Moon), Obj::bowl(Green)];
    let task = Task::AllIntoBowl {
        sel: Selector::Colour(Red),
        bowl: Obj::bowl(Green),
    };
    reference_ok(&task, &t);
    // A stack inside the bowl is in the bowl.
    passes(
        &task,
        &t,
        &[
            (b(Red, Moon), In(Obj::bowl(Green))),
            (b(Red, Star), On(b(Red, Moon))),
        ],
    );
    fails_with(
        &task,
        &t,
        &[(b(Red, Star), In(Obj::bowl(Green)))],
        "the red moon block is not in the green bowl",
    );
    assert_eq!(
        task.involved(&[b(Red, Star)]),
        None,
        "no bowl: not well posed"
    );
}

#[test]
fn all_to_region() {
    let t = [b(Red, Star), b(Blue, Star), b(Red, Moon)];
    let task = Task::AllToRegion {
        sel: Selector::Shape(Star),
        region: Region::TopLeft,
    };
    reference_ok(&task, &t);
    fails_with(
        &task,
        &t,
        &[
            (b(Red, Star), R(Region::TopLeft)),
            (b(Blue, Star), R(Region::TopRight)),
        ],
        "the blue star block is not at the top left corner",
    );
}

#[test]
fn stack() {
    let (r, bl, g) = (Obj::cube(Red), Obj::cube(Blue), Obj::cube(Green));
    let t = [g, b(Red, Star), r, bl];
    let task = Task::Stack {
        order: vec![r, bl, g],
    };
    reference_ok(&task, &t);
    let plan = task.plan(&t).unwrap();
    assert_eq!(plan.len(), 4);
    assert_eq!(plan[1].targets, vec!["ON TOP OF THE RED CUBE"]);
    fails_with(
        &task,
        &t,
        &[(g, On(r)), (bl, On(g))],
        "the blue cube is not on the red cube",
    );
    fails_with(
        &task,
        &t,
        &[(bl, On(r)), (r, R(Region::Middle))],
        "picking the red cube while the blue cube is on top of it",
    );
    // Moving the base first is fine.
    passes(
        &task,
        &t,
        &[(r, R(Region::Middle)), (bl, On(r)), (g, On(bl))],
    );
}

#[test]
fn stack_all() {
    let (r, y, g) = (Obj::cube(Red), Obj::cube(Yellow), Obj::cube(Green));
    let t = [r, b(Red, Star), y, g];
    let task = Task::StackAll {
        sel: Selector::Cubes,
    };
    reference_ok(&task, &t);
    passes(&task, &t, &[(r, On(g)), (y, On(r))]);
    fails_with(&task, &t, &[(y, On(r))], "the cubes form 2 towers, not one");
    fails_with(
        &task,
        &t,
        &[(y, On(r)), (g, On(r))],
        "illegal step 4: placing on the red cube while the yellow cube is on top of it",
    );
}

#[test]
fn corners() {
    let t = [
        b(Yellow, Square),
        b(Red, Square),
        Obj::bowl(Yellow),
        b(Green, Square),
    ];
    let task = Task::Corners {
        sel: Selector::Shape(Square),
    };
    reference_ok(&task, &t);
    passes(
        &task,
        &t,
        &[
            (b(Red, Square), R(Region::TopLeft)),
            (b(Yellow, Square), R(Region::BottomRight)),
            (b(Green, Square), R(Region::TopRight)),
        ],
    );
    fails_with(
        &task,
        &t,
        &[
            (b(Red, Square), R(Region::TopLeft)),
            (b(Yellow, Square), R(Region::TopLeft)),
            (b(Green, Square), R(Region::TopRight)),
        ],
        "share the top left corner",
    );
    fails_with(
        &task,
        &t,
        &[
            (b(Red, Square), R(Region::TopLeft)),
            (b(Yellow, Square), R(Region::Middle)),
            (b(Green, Square), R(Region::TopRight)),
        ],
        "the yellow square block is not in a corner",
    );
}

#[test]
fn row() {
    let (c, s, m) = (b(Green, Circle), b(Green, Semicircle), b(Green, Moon));
    let t = [s, b(Red, Circle), b(Blue, Semicircle), m, c];
    let task = Task::Row {
        sel: Selector::Colour(Green),
    };
    reference_ok(&task, &t);
    passes(&task, &t, &[(c, RowStart), (s, NextTo(c)), (m, NextTo(s))]);
    // The study's sample with an extra step: the first block moved again
    // breaks the row.
    fails_with(
        &task,
        &t,
        &[
            (c, RowStart),
            (s, NextTo(c)),
            (m, NextTo(s)),
            (c, NextTo(m)),
        ],
        "no object is at the start of the row",
    );
    fails_with(
        &task,
        &t,
        &[(c, RowStart), (s, NextTo(c)), (m, NextTo(c))],
        "more than one object is next to the green circle block",
    );
}

#[test]
fn row_order() {
    let (r, bl, g) = (Obj::cube(Red), Obj::cube(Blue), b(Green, Star));
    let t = [g, r, bl];
    let task = Task::RowOrder {
        order: vec![r, bl, g],
    };
    reference_ok(&task, &t);
    fails_with(
        &task,
        &t,
        &[(r, RowStart), (g, NextTo(r)), (bl, NextTo(g))],
        "the blue cube is not next to the red cube in the row",
    );
    fails_with(
        &task,
        &t,
        &[(bl, RowStart), (r, NextTo(bl)), (g, NextTo(r))],
        "the red cube is not at the start of the row",
    );
}

#[test]
fn traffic_light() {
    let (r, y, g) = (b(Red, Circle), b(Yellow, Circle), b(Green, Circle));
    let t = [b(Yellow, Moon), b(Blue, Circle), r, y, g];
    let task = Task::TrafficLight {
        sel: Selector::Shape(Circle),
    };
    reference_ok(&task, &t);
    passes(
        &task,
        &t,
        &[
            (g, R(Region::Bottom)),
            (y, R(Region::Middle)),
            (r, R(Region::Top)),
        ],
    );
    // The study's GPT-2 sample: red at the bottom, blue at the top.
    fails_with(
        &task,
        &t,
        &[
            (r, R(Region::Bottom)),
            (g, R(Region::Middle)),
            (b(Blue, Circle), R(Region::Top)),
        ],
        "the red circle block is not at the top of the table",
    );
}

#[test]
fn sort_by_colour() {
    let t = [
        b(Red, Star),
        Obj::cube(Red),
        b(Blue, Moon),
        b(Red, Circle),
        Obj::bowl(Blue),
    ];
    let task = Task::SortByColour;
    reference_ok(&task, &t);
    passes(
        &task,
        &t,
        &[
            (b(Blue, Moon), R(Region::BottomLeft)),
            (b(Red, Star), R(Region::TopRight)),
            (b(Red, Circle), On(b(Red, Star))),
        ],
    );
    fails_with(
        &task,
        &t,
        &[
            (b(Red, Star), R(Region::TopLeft)),
            (b(Blue, Moon), R(Region::TopRight)),
            (b(Red, Circle), R(Region::BottomLeft)),
        ],
        "the red blocks are in more than one corner",
    );
    fails_with(
        &task,
        &t,
        &[
            (b(Red, Star), R(Region::TopLeft)),
            (b(Blue, Moon), R(Region::TopLeft)),
            (b(Red, Circle), R(Region::TopLeft)),
        ],
        "the red and blue blocks share the top left corner",
    );
}

#[test]
fn next_to() {
    let (x, a) = (b(Red, Star), Obj::cube(Blue));
    let t = [a, x, b(Green, Moon)];
    let task = Task::NextTo { obj: x, anchor: a };
    reference_ok(&task, &t);
    passes(&task, &t, &[(a, NextTo(x))]);
    fails_with(
        &task,
        &t,
        &[(x, NextTo(b(Green, Moon)))],
        "the red star block is not next to the blue cube",
    );
    fails_with(
        &task,
        &t,
        &[(x, NextTo(Obj::cube(Yellow)))],
        "Yellow cube is not on the table",
    );
}

#[test]
fn place_one_and_two() {
    let (x, y) = (b(Red, Star), Obj::cube(Blue));
    let t = [y, Obj::bowl(Green), x];
    for target in [R(Region::Left), In(Obj::bowl(Green)), On(y)] {
        let task = Task::PlaceOne { obj: x, target };
        reference_ok(&task, &t);
        fails_with(&task, &t, &[(x, R(Region::Middle))], "is not");
    }
    let task = Task::PlaceTwo {
        a: x,
        ra: Region::TopLeft,
        b: y,
        rb: Region::BottomRight,
    };
    reference_ok(&task, &t);
    fails_with(
        &task,
        &t,
        &[(x, R(Region::BottomRight)), (y, R(Region::TopLeft))],
        "the red star block is not at the top left corner",
    );
    // Ending with the object in the gripper is not done.
    let mut plan = moves(&[(x, R(Region::TopLeft))]);
    plan.push(pick_step(3, y));
    assert!(outcome(&task, &t, &plan)
        .unwrap_err()
        .contains("the plan ends holding the blue cube"));
}

#[test]
fn every_generated_item_reads_back_to_its_plan_and_every_phrasing_occurs() {
    let g = generate(&Options::new(3000, 7, 0.1)).unwrap();
    let mut phrasings_seen: BTreeSet<&str> = BTreeSet::new();
    for r in g.train.records.iter().chain(&g.test.records) {
        let fam = r.family.as_deref().unwrap();
        let reading = read_command(&r.objects_on_table, &r.command, None)
            .unwrap_or_else(|| panic!("cannot read {:?}", r.command));
        assert_eq!(reading.task.family().name(), fam, "{}", r.command);
        assert_eq!(reading.plan, r.steps, "{}", r.command);
        let (_, p) = parse_command(&r.command, None).unwrap();
        assert_eq!(p.render(&reading.task).as_deref(), Some(r.command.as_str()));
        phrasings_seen.insert(p.id.as_str());
        // The plan lines round-trip through the COST step parser.
        let text: Vec<String> = r.steps.iter().map(Step::line).collect();
        assert_eq!(parse_plan(&text.join("\n")).0, r.steps);
        assert!(r.objects_on_table.len() > r.used_objects.len());
        // Tables are listed in the canonical order.
        let table = table_objects(&r.objects_on_table).unwrap();
        let mut sorted = table.clone();
        objects::canonical_order(&mut sorted);
        assert_eq!(table, sorted, "{:?}", r.objects_on_table);
        assert!(r.steps.len() >= 2 && r.steps.len() <= 8);
    }
    let all: BTreeSet<&str> = all_phrasings().iter().map(|p| p.id.as_str()).collect();
    assert_eq!(phrasings_seen, all);
    let ids: HashSet<&str> = all_phrasings().iter().map(|p| p.id.as_str()).collect();
    assert_eq!(ids.len(), all_phrasings().len());
    assert!(Family::ALL.len() >= 10);
    for f in Family::ALL {
        assert!(super::phrasing::family_phrasings(f).len() >= 6, "{f:?}");
    }
}

#[test]
fn commands_parse_case_insensitively() {
    let (task, p) = parse_command("arrange the SQUARE blocks in different corners", None).unwrap();
    assert_eq!(
        task,
        Task::Corners {
            sel: Selector::Shape(Square)
        }
    );
    assert_eq!(p.id, "corners/a/arrange");
    assert!(parse_command("Make me a sandwich.", None).is_none());
    assert!(parse_command("Put the purple cube in the red bowl.", None).is_none());
}

#[test]
fn prompts_parse() {
    let p = crate::cost::prompt_text(
        &["Red cube".to_string(), "O'Neil's bowl".to_string()],
        "Do it.",
    );
    let (o, c) = parse_prompt(&p).unwrap();
    assert_eq!(o, vec!["Red cube", "O'Neil's bowl"]);
    assert_eq!(c, "Do it.");
    assert_eq!(
        parse_python_list("['A', \"B\"]").unwrap(),
        vec!["A".to_string(), "B".to_string()]
    );
    assert!(parse_python_list("[A]").is_none());
    let oracle = OracleGenerator;
    let prompt = crate::cost::prompt_text(
        &["Red cube".into(), "Blue bowl".into()],
        "Put the red cube in the blue bowl.",
    );
    let g = oracle
        .generate(std::slice::from_ref(&prompt), &Sampling::default())
        .unwrap()
        .remove(0);
    assert_eq!(g.text.lines().count(), 2);
    assert!(g.text.ends_with("(ACTION: PLACE | TARGET: BLUE BOWL)"));
    let short = Sampling {
        max_new_tokens: 14,
        ..Sampling::default()
    };
    let g = oracle.generate(&[prompt], &short).unwrap().remove(0);
    assert_eq!(g.finish_reason, crate::lm::FinishReason::Length);
    assert_eq!(g.completion_tokens, 14);
    assert_eq!(g.text.lines().count(), 2, "{}", g.text);
}

#[test]
fn tabletop_prompts_are_put_in_canonical_order() {
    let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<String>>();
    let shuffled = names(&[
        "blue bowl",
        "Red cube",
        "Green star block",
        "Red moon block",
        "Blue star block",
    ]);
    assert_eq!(
        canonical_table(&shuffled).unwrap(),
        names(&[
            "Red moon block",
            "Green star block",
            "Blue star block",
            "Red cube",
            "blue bowl"
        ])
    );
    // Not a tabletop (unknown object, or a repeat): no order.
    assert!(canonical_table(&names(&["Red cube", "Sponge"])).is_none());
    assert!(canonical_table(&names(&["Red cube", "red cube"])).is_none());
    let cmd = "Put the red blocks in the blue bowl.";
    let order = Some(canonical_table as crate::lm::sample::TableOrderFn);
    let p = crate::cost::prompt_text(&shuffled, cmd);
    let want = crate::cost::prompt_text(&canonical_table(&shuffled).unwrap(), cmd);
    assert_eq!(crate::lm::sample::reorder_prompt(&p, order), want);
    assert_eq!(crate::lm::sample::reorder_prompt(&p, None), p);
    // A prompt not in the standard format is left as it is.
    let odd = format!("{p}Step 1.");
    assert_eq!(crate::lm::sample::reorder_prompt(&odd, order), odd);
    let kitchen = crate::cost::prompt_text(&names(&["Sponge", "Cup"]), "Wash the cup.");
    assert_eq!(crate::lm::sample::reorder_prompt(&kitchen, order), kitchen);
}

#[test]
fn dev_split_and_training_weights_leave_the_test_split_alone() {
    let base = generate(&Options::new(1500, 11, 0.1)).unwrap();
    let mut weights = BTreeMap::new();
    weights.insert(Family::NextTo, 0.25);
    weights.insert(Family::StackAll, 2.0);
    let opts = Options {
        dev: 100,
        train_weights: weights,
        ..Options::new(1500, 11, 0.1)
    };
    let g = generate(&opts).unwrap();
    assert_eq!(g.test.records, base.test.records);
    assert_eq!(g.dev.records.len(), 100);
    assert_eq!(g.train.records.len(), base.train.records.len());
    let key = |r: &crate::cost::Record| r.command.clone() + &r.objects_on_table.join(",");
    let test: HashSet<String> = g.test.records.iter().map(key).collect();
    let train: HashSet<String> = g.train.records.iter().map(key).collect();
    for r in &g.dev.records {
        let k = key(r);
        assert!(!test.contains(&k) && !train.contains(&k), "{}", r.command);
    }
    let share = |d: &crate::cost::Dataset, f: Family| {
        d.records
            .iter()
            .filter(|r| r.family.as_deref() == Some(f.name()))
            .count()
    };
    // next_to keeps about 1/8 of stack_all's share (0.25 / 2), from about 1.
    let (nt, sa) = (
        share(&g.train, Family::NextTo),
        share(&g.train, Family::StackAll),
    );
    assert!(nt * 4 < sa, "next_to {nt}, stack_all {sa}");
    let (nt0, sa0) = (
        share(&base.train, Family::NextTo),
        share(&base.train, Family::StackAll),
    );
    assert!(nt0 * 2 > sa0, "uniform: next_to {nt0}, stack_all {sa0}");
    assert!(g.manifest["families"]
        .as_array()
        .unwrap()
        .iter()
        .any(|f| f["train_weight"] == 0.25));
    assert!(parse_weight("stack_all=0").is_err());
    assert!(parse_weight("stacks=1")
        .unwrap_err()
        .contains("unknown family"));
    assert_eq!(parse_weight("corners=1.5").unwrap(), (Family::Corners, 1.5));
}
