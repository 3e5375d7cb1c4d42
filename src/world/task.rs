//! Command families: each a goal predicate on the final state and a
//! reference planner that reaches it.
//!
//! A goal is checked on the state a plan leaves, so any legal plan that
//! reaches it succeeds, not only the reference. Every goal also asks that the
//! gripper end empty and that no object the command does not involve was
//! moved. Reference plans are a deterministic function of the task and the
//! objects list: objects are handled in the order of the list unless the
//! command names an order, and every step has one canonical wording.

use std::collections::BTreeMap;

use crate::cost::Step;

use super::objects::{Colour, Kind, Obj};
use super::state::{pick_step, place_step, Pos, Region, Target, World};

/// The command families.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Family {
    /// Put blocks in the bowl of the same colour.
    SameColourBowls,
    /// Put all blocks of a colour or shape (or all cubes) in one bowl.
    AllIntoBowl,
    /// Put all blocks of a colour or shape (or all cubes) in one region.
    AllToRegion,
    /// Stack named objects in a named order.
    Stack,
    /// Stack all blocks of a colour or shape (or all cubes) into one tower.
    StackAll,
    /// One selected object in each corner.
    Corners,
    /// The selected objects in a row, any order.
    Row,
    /// Named objects in a row, in the named order.
    RowOrder,
    /// Red, yellow, green at the top, middle, bottom.
    TrafficLight,
    /// The blocks grouped by colour, one corner per colour.
    SortByColour,
    /// One object next to another.
    NextTo,
    /// One object to a region, into a bowl or on top of another.
    PlaceOne,
    /// Two objects to two regions.
    PlaceTwo,
}

impl Family {
    /// Every family.
    pub const ALL: [Family; 13] = [
        Family::SameColourBowls,
        Family::AllIntoBowl,
        Family::AllToRegion,
        Family::Stack,
        Family::StackAll,
        Family::Corners,
        Family::Row,
        Family::RowOrder,
        Family::TrafficLight,
        Family::SortByColour,
        Family::NextTo,
        Family::PlaceOne,
        Family::PlaceTwo,
    ];

    /// The family's name in datasets and tables.
    pub fn name(self) -> &'static str {
        match self {
            Family::SameColourBowls => "same_colour_bowls",
            Family::AllIntoBowl => "all_into_bowl",
            Family::AllToRegion => "all_to_region",
            Family::Stack => "stack",
            Family::StackAll => "stack_all",
            Family::Corners => "corners",
            Family::Row => "row",
            Family::RowOrder => "row_order",
            Family::TrafficLight => "traffic_light",
            Family::SortByColour => "sort_by_colour",
            Family::NextTo => "next_to",
            Family::PlaceOne => "place_one",
            Family::PlaceTwo => "place_two",
        }
    }

    /// The family with this name.
    pub fn parse(name: &str) -> Option<Family> {
        Family::ALL.into_iter().find(|f| f.name() == name)
    }
}

/// Which objects a command's noun phrase selects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Selector {
    /// `blocks`: every block (not cubes, not bowls).
    Blocks,
    /// `star blocks`: the blocks of a shape.
    Shape(super::objects::Shape),
    /// `red blocks`: the blocks of a colour.
    Colour(Colour),
    /// `cubes`: every cube.
    Cubes,
}

impl Selector {
    /// Whether the selector selects `o`.
    pub fn matches(self, o: &Obj) -> bool {
        match (self, o.kind) {
            (Selector::Blocks, Kind::Block(_)) => true,
            (Selector::Shape(s), Kind::Block(t)) => s == t,
            (Selector::Colour(c), Kind::Block(_)) => o.colour == c,
            (Selector::Cubes, Kind::Cube) => true,
            _ => false,
        }
    }

    /// The noun phrase: `blocks`, `star blocks`, `red blocks`, `cubes`.
    pub fn phrase(self) -> String {
        match self {
            Selector::Blocks => "blocks".into(),
            Selector::Shape(s) => format!("{} blocks", s.lower()),
            Selector::Colour(c) => format!("{} blocks", c.lower()),
            Selector::Cubes => "cubes".into(),
        }
    }

    /// Parse [`Selector::phrase`] (case-insensitive, `block`/`cube` singular too).
    pub fn parse(text: &str) -> Option<Selector> {
        let w = super::objects::words(text);
        let w: Vec<&str> = w.iter().map(String::as_str).collect();
        match w.as_slice() {
            ["blocks"] => Some(Selector::Blocks),
            ["cubes"] => Some(Selector::Cubes),
            [x, "blocks"] => Colour::parse(x)
                .map(Selector::Colour)
                .or_else(|| super::objects::Shape::parse(x).map(Selector::Shape)),
            _ => None,
        }
    }
}

/// One command's goal, with the parameters the command names.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Task {
    /// Every selected block whose colour has a bowl on the table is in that bowl.
    SameColourBowls {
        /// The blocks concerned.
        sel: Selector,
    },
    /// Every selected object is in the bowl.
    AllIntoBowl {
        /// The objects concerned.
        sel: Selector,
        /// The bowl.
        bowl: Obj,
    },
    /// Every selected object rests in the region.
    AllToRegion {
        /// The objects concerned.
        sel: Selector,
        /// The region.
        region: Region,
    },
    /// A tower of these objects, bottom first.
    Stack {
        /// Bottom to top.
        order: Vec<Obj>,
    },
    /// One tower of all selected objects, any order.
    StackAll {
        /// The objects concerned.
        sel: Selector,
    },
    /// Each selected object in a different corner.
    Corners {
        /// The objects concerned.
        sel: Selector,
    },
    /// The selected objects in one row, any order.
    Row {
        /// The objects concerned.
        sel: Selector,
    },
    /// These objects in one row, in this order.
    RowOrder {
        /// Start of the row first.
        order: Vec<Obj>,
    },
    /// The red, yellow and green selected objects at the top, middle and
    /// bottom of the table.
    TrafficLight {
        /// The objects concerned (a shape's blocks or the cubes).
        sel: Selector,
    },
    /// The blocks grouped by colour, each colour in its own corner.
    SortByColour,
    /// `obj` next to `anchor`.
    NextTo {
        /// The object moved.
        obj: Obj,
        /// The object it goes next to.
        anchor: Obj,
    },
    /// One object to a region, into a bowl or on top of another object.
    PlaceOne {
        /// The object moved.
        obj: Obj,
        /// Where it goes.
        target: Target,
    },
    /// Two objects to two regions.
    PlaceTwo {
        /// The first object.
        a: Obj,
        /// Its region.
        ra: Region,
        /// The second object.
        b: Obj,
        /// Its region.
        rb: Region,
    },
}

/// The traffic-light colours with their regions, top to bottom.
pub const TRAFFIC_LIGHT: [(Colour, Region); 3] = [
    (Colour::Red, Region::Top),
    (Colour::Yellow, Region::Middle),
    (Colour::Green, Region::Bottom),
];

impl Task {
    /// The task's family.
    pub fn family(&self) -> Family {
        match self {
            Task::SameColourBowls { .. } => Family::SameColourBowls,
            Task::AllIntoBowl { .. } => Family::AllIntoBowl,
            Task::AllToRegion { .. } => Family::AllToRegion,
            Task::Stack { .. } => Family::Stack,
            Task::StackAll { .. } => Family::StackAll,
            Task::Corners { .. } => Family::Corners,
            Task::Row { .. } => Family::Row,
            Task::RowOrder { .. } => Family::RowOrder,
            Task::TrafficLight { .. } => Family::TrafficLight,
            Task::SortByColour => Family::SortByColour,
            Task::NextTo { .. } => Family::NextTo,
            Task::PlaceOne { .. } => Family::PlaceOne,
            Task::PlaceTwo { .. } => Family::PlaceTwo,
        }
    }

    /// The objects that move, in the order the reference plan moves them,
    /// with where each goes; `None` when the task is not well posed on this
    /// table (a named object missing, nothing selected, a corner short).
    pub fn moves(&self, table: &[Obj]) -> Option<Vec<(Obj, Target)>> {
        let selected = |sel: &Selector| -> Vec<Obj> {
            table.iter().filter(|o| sel.matches(o)).copied().collect()
        };
        let has = |o: &Obj| table.contains(o);
        let distinct = |v: &[Obj]| {
            let mut s = v.to_vec();
            s.sort();
            s.dedup();
            s.len() == v.len()
        };
        let m: Vec<(Obj, Target)> = match self {
            Task::SameColourBowls { sel } => selected(sel)
                .into_iter()
                .filter(|o| has(&Obj::bowl(o.colour)))
                .map(|o| (o, Target::In(Obj::bowl(o.colour))))
                .collect(),
            Task::AllIntoBowl { sel, bowl } => {
                if !has(bowl) || !bowl.is_bowl() {
                    return None;
                }
                selected(sel)
                    .into_iter()
                    .map(|o| (o, Target::In(*bowl)))
                    .collect()
            }
            Task::AllToRegion { sel, region } => selected(sel)
                .into_iter()
                .map(|o| (o, Target::Region(*region)))
                .collect(),
            Task::Stack { order } | Task::RowOrder { order } => {
                if order.len() < 2
                    || !distinct(order)
                    || order.iter().any(|o| !has(o) || o.is_bowl())
                {
                    return None;
                }
                let stack = matches!(self, Task::Stack { .. });
                let mut v = Vec::new();
                if !stack {
                    v.push((order[0], Target::RowStart));
                }
                for w in order.windows(2) {
                    v.push((
                        w[1],
                        if stack {
                            Target::On(w[0])
                        } else {
                            Target::NextTo(w[0])
                        },
                    ));
                }
                v
            }
            Task::StackAll { sel } => {
                let s = selected(sel);
                if s.len() < 2 {
                    return None;
                }
                s.windows(2).map(|w| (w[1], Target::On(w[0]))).collect()
            }
            Task::Corners { sel } => {
                let s = selected(sel);
                if s.len() > 4 {
                    return None;
                }
                s.into_iter()
                    .zip(Region::CORNERS)
                    .map(|(o, r)| (o, Target::Region(r)))
                    .collect()
            }
            Task::Row { sel } => {
                let s = selected(sel);
                let mut v = Vec::new();
                for (i, o) in s.iter().enumerate() {
                    v.push((
                        *o,
                        if i == 0 {
                            Target::RowStart
                        } else {
                            Target::NextTo(s[i - 1])
                        },
                    ));
                }
                v
            }
            Task::TrafficLight { sel } => {
                let mut v = Vec::new();
                for (c, r) in TRAFFIC_LIGHT {
                    let o = table.iter().find(|o| o.colour == c && sel.matches(o))?;
                    if table
                        .iter()
                        .filter(|o| o.colour == c && sel.matches(o))
                        .count()
                        != 1
                    {
                        return None;
                    }
                    v.push((*o, Target::Region(r)));
                }
                v
            }
            Task::SortByColour => {
                let blocks = selected(&Selector::Blocks);
                let mut corner: BTreeMap<Colour, Region> = BTreeMap::new();
                let mut v = Vec::new();
                for o in blocks {
                    let n = corner.len();
                    let r = *corner.entry(o.colour).or_insert_with(|| {
                        Region::CORNERS.get(n).copied().unwrap_or(Region::Middle)
                    });
                    v.push((o, Target::Region(r)));
                }
                if corner.len() > 4 {
                    return None;
                }
                v
            }
            Task::NextTo { obj, anchor } => {
                if !has(obj) || !has(anchor) || obj == anchor || obj.is_bowl() {
                    return None;
                }
                vec![(*obj, Target::NextTo(*anchor))]
            }
            Task::PlaceOne { obj, target } => {
                let ok = match target {
                    Target::Region(_) => true,
                    Target::In(b) => has(b) && b.is_bowl(),
                    Target::On(x) => has(x) && !x.is_bowl() && x != obj,
                    _ => false,
                };
                if !has(obj) || obj.is_bowl() || !ok {
                    return None;
                }
                vec![(*obj, *target)]
            }
            Task::PlaceTwo { a, ra, b, rb } => {
                if !has(a) || !has(b) || a == b || a.is_bowl() || b.is_bowl() {
                    return None;
                }
                vec![(*a, Target::Region(*ra)), (*b, Target::Region(*rb))]
            }
        };
        (!m.is_empty()).then_some(m)
    }

    /// The objects the command involves: those that move and those it names
    /// as places (bowls, anchors, the bottom of a tower).
    pub fn involved(&self, table: &[Obj]) -> Option<Vec<Obj>> {
        let moves = self.moves(table)?;
        let mut v: Vec<Obj> = Vec::new();
        let mut add = |o: Obj| {
            if !v.contains(&o) {
                v.push(o);
            }
        };
        for (o, t) in &moves {
            add(*o);
            if let Target::In(x) | Target::On(x) | Target::NextTo(x) = t {
                add(*x);
            }
        }
        let mut ordered: Vec<Obj> = table.iter().filter(|o| v.contains(o)).copied().collect();
        ordered.dedup();
        Some(ordered)
    }

    /// The reference plan on this table.
    pub fn plan(&self, table: &[Obj]) -> Option<Vec<Step>> {
        let moves = self.moves(table)?;
        let mut steps = Vec::with_capacity(moves.len() * 2);
        for (o, t) in moves {
            steps.push(pick_step(steps.len() + 1, o));
            steps.push(place_step(steps.len() + 1, o, t));
        }
        Some(steps)
    }

    /// Check the goal on a final state; the error says what is wrong.
    pub fn check(&self, w: &World) -> Result<(), String> {
        self.check_goal(w)?;
        let involved = self.involved(&w.objects).unwrap_or_default();
        for (i, o) in w.objects.iter().enumerate() {
            if w.moved[i] && !involved.contains(o) {
                return Err(format!(
                    "moved the {}, which the command does not involve",
                    o.lower()
                ));
            }
        }
        Ok(())
    }

    fn check_goal(&self, w: &World) -> Result<(), String> {
        let table = &w.objects;
        if self.moves(table).is_none() {
            return Err("the command does not apply to these objects".into());
        }
        if let Some(h) = w.holding {
            return Err(format!(
                "the plan ends holding the {}",
                w.objects[h].lower()
            ));
        }
        let idx = |o: &Obj| w.index(*o).expect("involved objects are on the table");
        let name = |o: &Obj| o.lower();
        let in_region = |o: &Obj, r: Region| -> Result<(), String> {
            if w.rests(idx(o)) == Pos::Region(r) {
                Ok(())
            } else {
                Err(format!("the {} is not at the {}", name(o), r.phrase()))
            }
        };
        let in_bowl = |o: &Obj, b: &Obj| -> Result<(), String> {
            if w.rests(idx(o)) == Pos::In(idx(b)) {
                Ok(())
            } else {
                Err(format!("the {} is not in the {}", name(o), name(b)))
            }
        };
        let selected = |sel: &Selector| -> Vec<Obj> {
            table.iter().filter(|o| sel.matches(o)).copied().collect()
        };
        match self {
            Task::SameColourBowls { .. } | Task::AllIntoBowl { .. } => {
                for (o, t) in self.moves(table).unwrap_or_default() {
                    if let Target::In(b) = t {
                        in_bowl(&o, &b)?;
                    }
                }
                Ok(())
            }
            Task::AllToRegion { sel, region } => {
                for o in selected(sel) {
                    in_region(&o, *region)?;
                }
                Ok(())
            }
            Task::PlaceTwo { a, ra, b, rb } => {
                in_region(a, *ra)?;
                in_region(b, *rb)
            }
            Task::TrafficLight { .. } => {
                for (o, t) in self.moves(table).unwrap_or_default() {
                    if let Target::Region(r) = t {
                        in_region(&o, r)?;
                    }
                }
                Ok(())
            }
            Task::PlaceOne { obj, target } => match target {
                Target::Region(r) => in_region(obj, *r),
                Target::In(b) => in_bowl(obj, b),
                Target::On(x) => {
                    if w.pos[idx(obj)] == Pos::On(idx(x)) {
                        Ok(())
                    } else {
                        Err(format!("the {} is not on the {}", name(obj), name(x)))
                    }
                }
                _ => Err("no such goal".into()),
            },
            Task::NextTo { obj, anchor } => {
                let (i, j) = (idx(obj), idx(anchor));
                if w.pos[i] == Pos::NextTo(j) || w.pos[j] == Pos::NextTo(i) {
                    Ok(())
                } else {
                    Err(format!(
                        "the {} is not next to the {}",
                        name(obj),
                        name(anchor)
                    ))
                }
            }
            Task::Stack { order } => {
                for p in order.windows(2) {
                    if w.pos[idx(&p[1])] != Pos::On(idx(&p[0])) {
                        return Err(format!("the {} is not on the {}", name(&p[1]), name(&p[0])));
                    }
                }
                Ok(())
            }
            Task::StackAll { sel } => {
                let s = selected(sel);
                let ids: Vec<usize> = s.iter().map(idx).collect();
                let bases: Vec<&Obj> = s
                    .iter()
                    .zip(&ids)
                    .filter(|(_, &i)| !matches!(w.pos[i], Pos::On(j) if ids.contains(&j)))
                    .map(|(o, _)| o)
                    .collect();
                if bases.len() == 1 {
                    Ok(())
                } else {
                    Err(format!(
                        "the {} form {} towers, not one",
                        sel.phrase(),
                        bases.len()
                    ))
                }
            }
            Task::Corners { sel } => {
                let mut used: Vec<Region> = Vec::new();
                for o in selected(sel) {
                    match w.rests(idx(&o)) {
                        Pos::Region(r) if r.is_corner() => {
                            if used.contains(&r) {
                                return Err(format!(
                                    "two of the {} share the {}",
                                    sel.phrase(),
                                    r.phrase()
                                ));
                            }
                            used.push(r);
                        }
                        _ => return Err(format!("the {} is not in a corner", name(&o))),
                    }
                }
                Ok(())
            }
            Task::SortByColour => {
                let mut corner: BTreeMap<Colour, Region> = BTreeMap::new();
                for o in selected(&Selector::Blocks) {
                    let r = match w.rests(idx(&o)) {
                        Pos::Region(r) if r.is_corner() => r,
                        _ => return Err(format!("the {} is not in a corner", name(&o))),
                    };
                    match corner.get(&o.colour) {
                        Some(&c) if c != r => {
                            return Err(format!(
                                "the {} blocks are in more than one corner",
                                o.colour.lower()
                            ))
                        }
                        Some(_) => {}
                        None => {
                            if let Some((c, _)) = corner.iter().find(|(_, &x)| x == r) {
                                return Err(format!(
                                    "the {} and {} blocks share the {}",
                                    c.lower(),
                                    o.colour.lower(),
                                    r.phrase()
                                ));
                            }
                            corner.insert(o.colour, r);
                        }
                    }
                }
                Ok(())
            }
            Task::Row { sel } => row_check(w, &selected(sel), false),
            Task::RowOrder { order } => row_check(w, order, true),
        }
    }
}

/// The objects form one row: one at the start, each next one next to the
/// previous (in the given order when `ordered`).
fn row_check(w: &World, objs: &[Obj], ordered: bool) -> Result<(), String> {
    let ids: Vec<usize> = objs
        .iter()
        .map(|o| w.index(*o).expect("on the table"))
        .collect();
    let starts: Vec<usize> = ids
        .iter()
        .copied()
        .filter(|&i| w.pos[i] == Pos::RowStart)
        .collect();
    let first = if ordered {
        Some(ids[0])
    } else {
        starts.first().copied()
    };
    let Some(first) = first.filter(|&f| w.pos[f] == Pos::RowStart) else {
        return Err(match objs.first() {
            Some(o) if ordered => format!("the {} is not at the start of the row", o.lower()),
            _ => "no object is at the start of the row".into(),
        });
    };
    if starts.len() > 1 {
        return Err("more than one object is at the start of the row".into());
    }
    let mut chain = vec![first];
    while chain.len() < ids.len() {
        let cur = *chain.last().expect("non-empty");
        let next: Vec<usize> = ids
            .iter()
            .copied()
            .filter(|&i| w.pos[i] == Pos::NextTo(cur) && !chain.contains(&i))
            .collect();
        let want = if ordered {
            Some(ids[chain.len()])
        } else {
            None
        };
        match (next.as_slice(), want) {
            ([n], None) => chain.push(*n),
            ([n], Some(x)) if *n == x => chain.push(*n),
            (_, Some(x)) => {
                return Err(format!(
                    "the {} is not next to the {} in the row",
                    w.objects[x].lower(),
                    w.objects[cur].lower()
                ))
            }
            ([], None) => {
                return Err(format!(
                    "the row breaks after the {}",
                    w.objects[cur].lower()
                ))
            }
            (_, None) => {
                return Err(format!(
                    "more than one object is next to the {}",
                    w.objects[cur].lower()
                ))
            }
        }
    }
    Ok(())
}
