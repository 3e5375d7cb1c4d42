//! The world state, the two actions and plan execution.
//!
//! Objects rest loose on the table, in a named region (corners, sides,
//! middle), at the start of a row, next to another object, on top of another
//! object, or in a bowl; one gripper holds at most one object. `PICK X` and
//! `PLACE … at/in/on Y` change the state; [`World::run`] reports the first
//! illegal step or leaves the final state for the goal check.

use std::fmt;

use crate::cost::Step;

use super::objects::{words, Obj};

/// A named region of the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Region {
    /// The top left corner.
    TopLeft,
    /// The top right corner.
    TopRight,
    /// The bottom left corner.
    BottomLeft,
    /// The bottom right corner.
    BottomRight,
    /// The top (side) of the table.
    Top,
    /// The bottom (side) of the table.
    Bottom,
    /// The left side of the table.
    Left,
    /// The right side of the table.
    Right,
    /// The middle of the table.
    Middle,
}

impl Region {
    /// Every region.
    pub const ALL: [Region; 9] = [
        Region::TopLeft,
        Region::TopRight,
        Region::BottomLeft,
        Region::BottomRight,
        Region::Top,
        Region::Bottom,
        Region::Left,
        Region::Right,
        Region::Middle,
    ];
    /// The four corners, in the order plans fill them.
    pub const CORNERS: [Region; 4] = [
        Region::TopLeft,
        Region::TopRight,
        Region::BottomLeft,
        Region::BottomRight,
    ];

    /// Whether this is a corner.
    pub fn is_corner(self) -> bool {
        Region::CORNERS.contains(&self)
    }

    /// The phrase a command uses, without article: `top left corner`,
    /// `top of the table`, `left side of the table`, `middle of the table`.
    pub fn phrase(self) -> &'static str {
        match self {
            Region::TopLeft => "top left corner",
            Region::TopRight => "top right corner",
            Region::BottomLeft => "bottom left corner",
            Region::BottomRight => "bottom right corner",
            Region::Top => "top of the table",
            Region::Bottom => "bottom of the table",
            Region::Left => "left side of the table",
            Region::Right => "right side of the table",
            Region::Middle => "middle of the table",
        }
    }

    /// The preposition a command puts before [`Region::phrase`].
    pub fn preposition(self) -> &'static str {
        match self {
            Region::Top | Region::Bottom => "at",
            Region::Left | Region::Right => "on",
            _ => "in",
        }
    }

    /// The canonical step target: `TOP LEFT CORNER`, `TOP OF THE TABLE`.
    pub fn target(self) -> String {
        self.phrase().to_ascii_uppercase()
    }

    /// The region named by normalized words (no articles, no `of the table`).
    fn from_words(w: &[&str]) -> Option<Region> {
        Some(match w {
            ["top", "left", "corner"] | ["top", "left"] | ["upper", "left", "corner"] => {
                Region::TopLeft
            }
            ["top", "right", "corner"] | ["top", "right"] | ["upper", "right", "corner"] => {
                Region::TopRight
            }
            ["bottom", "left", "corner"] | ["bottom", "left"] | ["lower", "left", "corner"] => {
                Region::BottomLeft
            }
            ["bottom", "right", "corner"] | ["bottom", "right"] | ["lower", "right", "corner"] => {
                Region::BottomRight
            }
            ["top"] | ["top", "side"] | ["top", "edge"] => Region::Top,
            ["bottom"] | ["bottom", "side"] | ["bottom", "edge"] => Region::Bottom,
            ["left"] | ["left", "side"] | ["left", "edge"] => Region::Left,
            ["right"] | ["right", "side"] | ["right", "edge"] => Region::Right,
            ["middle"] | ["center"] | ["centre"] => Region::Middle,
            _ => return None,
        })
    }
}

/// Where a `PLACE` step puts the held object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Target {
    /// A region of the table.
    Region(Region),
    /// The first position of a row.
    RowStart,
    /// Into a bowl.
    In(Obj),
    /// On top of a block or cube.
    On(Obj),
    /// Next to an object (the next position of a row).
    NextTo(Obj),
}

impl Target {
    /// The canonical step target: `TOP LEFT CORNER`, `RED BOWL`,
    /// `ON TOP OF THE BLUE CUBE`, `NEXT TO THE GREEN CIRCLE BLOCK`,
    /// `START OF THE ROW`.
    pub fn name(&self) -> String {
        match self {
            Target::Region(r) => r.target(),
            Target::RowStart => "START OF THE ROW".into(),
            Target::In(b) => b.upper(),
            Target::On(o) => format!("ON TOP OF THE {}", o.upper()),
            Target::NextTo(o) => format!("NEXT TO THE {}", o.upper()),
        }
    }

    /// The phrase a command uses, with its preposition: `in the red bowl`,
    /// `on top of the blue cube`, `in the top left corner`.
    pub fn phrase(&self) -> String {
        match self {
            Target::Region(r) => format!("{} the {}", r.preposition(), r.phrase()),
            Target::RowStart => "at the start of the row".into(),
            Target::In(b) => format!("in the {}", b.lower()),
            Target::On(o) => format!("on top of the {}", o.lower()),
            Target::NextTo(o) => format!("next to the {}", o.lower()),
        }
    }

    /// Parse a step target or a command's location phrase, case-insensitively
    /// and tolerantly (`TOP LEFT CORNER`, `the top left corner of the table`,
    /// `in the RED BOWL`, `NEXT TO THE GREEN CIRCLE BLOCK`, `on top of the red
    /// cube`, `RED CUBE`, `START of the ROW`). A block or cube named alone is
    /// `On` it; a bowl named alone is `In` it.
    pub fn parse(text: &str) -> Option<Target> {
        let all = words(text);
        let mut w: Vec<&str> = all.iter().map(String::as_str).collect();
        // Leading prepositions and articles.
        loop {
            match w.first() {
                Some(&("to" | "at" | "in" | "into" | "inside" | "onto" | "the" | "a" | "an")) => {
                    w.remove(0);
                }
                Some(&"on") if w.get(1) != Some(&"top") => {
                    w.remove(0);
                }
                _ => break,
            }
        }
        let rest = |w: &[&str]| w.join(" ");
        match w.as_slice() {
            ["next", "to", r @ ..] | ["beside", r @ ..] | ["adjacent", "to", r @ ..] => {
                return Obj::parse(&rest(r)).map(Target::NextTo);
            }
            ["on", "top", "of", r @ ..] | ["top", "of", r @ ..] | ["on", r @ ..]
                if !matches!(r, ["the", "table"] | ["table"]) && !r.is_empty() =>
            {
                if let Some(o) = Obj::parse(&rest(r)) {
                    return (!o.is_bowl()).then_some(Target::On(o));
                }
            }
            [_, ..] => {}
            [] => return None,
        }
        let trimmed: Vec<&str> = {
            let mut t = w.clone();
            for tail in [
                &["of", "the", "table"][..],
                &["of", "table"][..],
                &["of", "the", "row"][..],
                &["of", "row"][..],
                &["table"][..],
                &["row"][..],
            ] {
                if t.len() > tail.len() && t.ends_with(tail) {
                    t.truncate(t.len() - tail.len());
                    break;
                }
            }
            t
        };
        let row_words = w.contains(&"row");
        if row_words
            && matches!(
                trimmed.as_slice(),
                ["start"] | ["beginning"] | ["first", "position"] | ["first", "place"]
            )
        {
            return Some(Target::RowStart);
        }
        if !row_words {
            if let Some(r) = Region::from_words(&trimmed) {
                return Some(Target::Region(r));
            }
        }
        let o = Obj::parse(&w.join(" "))?;
        Some(if o.is_bowl() {
            Target::In(o)
        } else {
            Target::On(o)
        })
    }
}

/// Where an object is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Pos {
    /// On the table, in no named place (the start state).
    Loose,
    /// In a named region.
    Region(Region),
    /// At the start of a row.
    RowStart,
    /// Next to the object with this index.
    NextTo(usize),
    /// On top of the object with this index.
    On(usize),
    /// In the bowl with this index.
    In(usize),
    /// In the gripper.
    Held,
}

/// Why a step cannot be carried out.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Illegal {
    /// An action other than PICK and PLACE.
    UnknownAction(String),
    /// A target that names no object of the domain.
    UnknownObject(String),
    /// A target that names no location.
    UnknownLocation(String),
    /// An object of the domain that is not on the table.
    NotOnTable(String),
    /// PICK while the gripper holds something.
    PickWhileHolding {
        /// The object named by the step.
        picked: String,
        /// The object in the gripper.
        held: String,
    },
    /// PICK of a bowl.
    PickBowl(String),
    /// PICK of an object with another on top of it.
    Covered {
        /// The object named by the step.
        picked: String,
        /// The object on top of it.
        by: String,
    },
    /// PLACE with an empty gripper.
    PlaceWhileEmpty,
    /// PLACE naming an object other than the held one.
    NotHeld {
        /// The object the step names.
        named: String,
        /// The object in the gripper.
        held: String,
    },
    /// PLACE on or next to the held object itself.
    OnItself(String),
    /// PLACE on top of an object that has another on top of it.
    NotClear {
        /// The object placed on.
        target: String,
        /// The object already on top of it.
        by: String,
    },
}

impl fmt::Display for Illegal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Illegal::UnknownAction(a) => {
                write!(f, "unknown action {a:?} (the tabletop has PICK and PLACE)")
            }
            Illegal::UnknownObject(o) => write!(f, "unknown object {o:?}"),
            Illegal::UnknownLocation(l) => write!(f, "unknown location {l:?}"),
            Illegal::NotOnTable(o) => write!(f, "{o} is not on the table"),
            Illegal::PickWhileHolding { picked, held } => {
                write!(f, "picking the {picked} while holding the {held}")
            }
            Illegal::PickBowl(b) => write!(f, "picking the {b}: bowls stay on the table"),
            Illegal::Covered { picked, by } => {
                write!(f, "picking the {picked} while the {by} is on top of it")
            }
            Illegal::PlaceWhileEmpty => write!(f, "placing while the gripper is empty"),
            Illegal::NotHeld { named, held } => {
                write!(f, "placing the {named} while holding the {held}")
            }
            Illegal::OnItself(o) => write!(f, "placing the {o} on or next to itself"),
            Illegal::NotClear { target, by } => {
                write!(f, "placing on the {target} while the {by} is on top of it")
            }
        }
    }
}

/// The first illegal step of a plan.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StepFailure {
    /// 1-based position of the step in the plan.
    pub step: usize,
    /// Why it is illegal.
    pub illegal: Illegal,
}

impl fmt::Display for StepFailure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "step {}: {}", self.step, self.illegal)
    }
}

/// The tabletop: the objects on it, where each is, and the gripper.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct World {
    /// The objects on the table, in the order of the objects list.
    pub objects: Vec<Obj>,
    /// Where each object is.
    pub pos: Vec<Pos>,
    /// The index of the held object.
    pub holding: Option<usize>,
    /// Which objects were picked at least once.
    pub moved: Vec<bool>,
}

impl World {
    /// The start state: every object loose on the table, the gripper empty.
    pub fn new(objects: &[Obj]) -> World {
        World {
            objects: objects.to_vec(),
            pos: vec![Pos::Loose; objects.len()],
            holding: None,
            moved: vec![false; objects.len()],
        }
    }

    /// The index of an object on the table.
    pub fn index(&self, o: Obj) -> Option<usize> {
        self.objects.iter().position(|x| *x == o)
    }

    /// The object on top of `i`, if any.
    pub fn on_top_of(&self, i: usize) -> Option<usize> {
        self.pos.iter().position(|p| *p == Pos::On(i))
    }

    /// Where the bottom of `i`'s stack rests (`i`'s own place when it is
    /// not on another object).
    pub fn rests(&self, i: usize) -> Pos {
        let mut cur = i;
        for _ in 0..=self.objects.len() {
            match self.pos[cur] {
                Pos::On(j) => cur = j,
                p => return p,
            }
        }
        self.pos[cur]
    }

    fn resolve_object(&self, text: &str) -> Result<usize, Illegal> {
        let o = Obj::parse(text).ok_or_else(|| Illegal::UnknownObject(text.trim().to_string()))?;
        self.index(o)
            .ok_or_else(|| Illegal::NotOnTable(o.name().to_string()))
    }

    fn resolve_target(&self, text: &str) -> Result<(Target, Option<usize>), Illegal> {
        let t =
            Target::parse(text).ok_or_else(|| Illegal::UnknownLocation(text.trim().to_string()))?;
        let obj = match t {
            Target::In(o) | Target::On(o) | Target::NextTo(o) => Some(o),
            _ => None,
        };
        match obj {
            None => Ok((t, None)),
            Some(o) => match self.index(o) {
                Some(i) => Ok((t, Some(i))),
                None => Err(Illegal::NotOnTable(o.name())),
            },
        }
    }

    /// Carry out one step.
    pub fn apply(&mut self, step: &Step) -> Result<(), Illegal> {
        let action = step.action.trim().to_ascii_uppercase();
        match action.as_str() {
            "PICK" | "PICK UP" => {
                let name = step.targets.first().map(String::as_str).unwrap_or("");
                let i = self.resolve_object(name)?;
                if let Some(h) = self.holding {
                    return Err(Illegal::PickWhileHolding {
                        picked: self.objects[i].lower(),
                        held: self.objects[h].lower(),
                    });
                }
                if self.objects[i].is_bowl() {
                    return Err(Illegal::PickBowl(self.objects[i].lower()));
                }
                if let Some(j) = self.on_top_of(i) {
                    return Err(Illegal::Covered {
                        picked: self.objects[i].lower(),
                        by: self.objects[j].lower(),
                    });
                }
                // Whatever stood next to it no longer does.
                for p in self.pos.iter_mut() {
                    if *p == Pos::NextTo(i) {
                        *p = Pos::Loose;
                    }
                }
                self.pos[i] = Pos::Held;
                self.holding = Some(i);
                self.moved[i] = true;
                Ok(())
            }
            "PLACE" | "PUT" => {
                let Some(h) = self.holding else {
                    return Err(Illegal::PlaceWhileEmpty);
                };
                // `TARGET: <object>, <location>` names the held object first.
                let loc = match step.targets.as_slice() {
                    [only] => only.as_str(),
                    [first, second, ..] => {
                        let named = self.resolve_object(first)?;
                        if named != h {
                            return Err(Illegal::NotHeld {
                                named: self.objects[named].lower(),
                                held: self.objects[h].lower(),
                            });
                        }
                        second.as_str()
                    }
                    [] => "",
                };
                let (t, obj) = self.resolve_target(loc)?;
                if obj == Some(h) {
                    return Err(Illegal::OnItself(self.objects[h].lower()));
                }
                let p = match (t, obj) {
                    (Target::Region(r), _) => Pos::Region(r),
                    (Target::RowStart, _) => Pos::RowStart,
                    (Target::In(_), Some(b)) => Pos::In(b),
                    (Target::On(_), Some(j)) => {
                        if self.objects[j].is_bowl() {
                            Pos::In(j)
                        } else {
                            if let Some(k) = self.on_top_of(j) {
                                return Err(Illegal::NotClear {
                                    target: self.objects[j].lower(),
                                    by: self.objects[k].lower(),
                                });
                            }
                            Pos::On(j)
                        }
                    }
                    (Target::NextTo(_), Some(j)) => Pos::NextTo(j),
                    _ => return Err(Illegal::UnknownLocation(loc.to_string())),
                };
                self.pos[h] = p;
                self.holding = None;
                Ok(())
            }
            _ => Err(Illegal::UnknownAction(step.action.trim().to_string())),
        }
    }

    /// Carry out a plan; the first illegal step stops it.
    pub fn run(&mut self, steps: &[Step]) -> Result<(), StepFailure> {
        for (k, s) in steps.iter().enumerate() {
            self.apply(s).map_err(|illegal| StepFailure {
                step: k + 1,
                illegal,
            })?;
        }
        Ok(())
    }
}

/// The canonical `PICK` step of the reference plans.
pub fn pick_step(index: usize, o: Obj) -> Step {
    Step {
        index,
        text: format!("PICK up the {}.", o.upper()),
        action: "PICK".into(),
        targets: vec![o.upper()],
    }
}

/// The canonical `PLACE` step of the reference plans.
pub fn place_step(index: usize, o: Obj, t: Target) -> Step {
    let l = o.lower();
    let text = match t {
        Target::Region(r) if r.is_corner() => {
            format!("PLACE the {l} in the {} of the table.", r.target())
        }
        Target::Region(Region::Middle) => format!("PLACE the {l} in the MIDDLE of the table."),
        Target::Region(r) => {
            let (side, _) = r
                .phrase()
                .split_once(" of the ")
                .unwrap_or((r.phrase(), ""));
            format!(
                "PLACE the {l} {} the {} of the table.",
                r.preposition(),
                side.to_ascii_uppercase()
            )
        }
        Target::RowStart => format!("PLACE the {l} at the START of the ROW."),
        Target::In(b) => format!("PLACE the {l} in the {}.", b.upper()),
        Target::On(x) => format!("PLACE the {l} on top of the {}.", x.upper()),
        Target::NextTo(x) => format!("PLACE the {l} NEXT TO THE {}.", x.upper()),
    };
    Step {
        index,
        text,
        action: "PLACE".into(),
        targets: vec![t.name()],
    }
}

#[cfg(test)]
mod tests {
    use super::super::objects::{Colour, Shape};
    use super::*;
    use crate::cost::parse_step;

    fn red_sq() -> Obj {
        Obj::block(Colour::Red, Shape::Square)
    }

    #[test]
    fn parses_targets() {
        let g = Obj::block(Colour::Green, Shape::Circle);
        let cases: Vec<(&str, Target)> = vec![
            ("TOP LEFT CORNER", Target::Region(Region::TopLeft)),
            (
                "the top left corner of the table",
                Target::Region(Region::TopLeft),
            ),
            ("MIDDLE OF THE TABLE", Target::Region(Region::Middle)),
            ("BOTTOM OF THE TABLE", Target::Region(Region::Bottom)),
            ("left side of the table", Target::Region(Region::Left)),
            ("RED BOWL", Target::In(Obj::bowl(Colour::Red))),
            ("in the red bowl", Target::In(Obj::bowl(Colour::Red))),
            ("on the red bowl", Target::In(Obj::bowl(Colour::Red))),
            ("NEXT TO THE GREEN CIRCLE BLOCK", Target::NextTo(g)),
            ("START of the ROW", Target::RowStart),
            ("on top of the red cube", Target::On(Obj::cube(Colour::Red))),
            ("TOP OF THE RED CUBE", Target::On(Obj::cube(Colour::Red))),
            ("RED CUBE", Target::On(Obj::cube(Colour::Red))),
            ("top of the table", Target::Region(Region::Top)),
        ];
        for (s, t) in cases {
            assert_eq!(Target::parse(s), Some(t), "{s}");
            assert_eq!(Target::parse(&t.name()), Some(t), "{}", t.name());
            assert_eq!(Target::parse(&t.phrase()), Some(t), "{}", t.phrase());
        }
        for r in Region::ALL {
            assert_eq!(Target::parse(&r.target()), Some(Target::Region(r)));
        }
        assert_eq!(Target::parse("the moon"), None);
        assert_eq!(Target::parse("next to the sink"), None);
        assert_eq!(Target::parse("on top of the red bowl"), None);
    }

    #[test]
    fn executes_and_reports_illegal_steps() {
        let objs = [red_sq(), Obj::bowl(Colour::Red), Obj::cube(Colour::Blue)];
        let plan = [
            pick_step(1, red_sq()),
            place_step(2, red_sq(), Target::In(Obj::bowl(Colour::Red))),
        ];
        let mut w = World::new(&objs);
        w.run(&plan).unwrap();
        assert_eq!(w.pos[0], Pos::In(1));
        assert_eq!(w.holding, None);

        let step = |l: &str| parse_step(l).unwrap();
        let bad = |lines: &[&str]| {
            let mut w = World::new(&objs);
            let steps: Vec<Step> = lines.iter().map(|l| step(l)).collect();
            w.run(&steps).unwrap_err()
        };
        let e = bad(&[
            "Step 1. PICK up the RED SQUARE BLOCK. (ACTION: PICK | TARGET: RED SQUARE BLOCK)",
            "Step 2. PICK up the BLUE CUBE. (ACTION: PICK | TARGET: BLUE CUBE)",
        ]);
        assert_eq!(e.step, 2);
        assert!(matches!(e.illegal, Illegal::PickWhileHolding { .. }));
        let e = bad(&["Step 1. PICK up the GREEN CUBE. (ACTION: PICK | TARGET: GREEN CUBE)"]);
        assert_eq!(e.illegal, Illegal::NotOnTable("Green cube".into()));
        let e = bad(&["Step 1. PLACE it. (ACTION: PLACE | TARGET: RED BOWL)"]);
        assert_eq!(e.illegal, Illegal::PlaceWhileEmpty);
        let e = bad(&["Step 1. PICK up the thing. (ACTION: PICK | TARGET: PURPLE THING)"]);
        assert!(matches!(e.illegal, Illegal::UnknownObject(_)));
        let e = bad(&[
            "Step 1. PICK up the BLUE CUBE. (ACTION: PICK | TARGET: BLUE CUBE)",
            "Step 2. PLACE it on the moon. (ACTION: PLACE | TARGET: THE MOON)",
        ]);
        assert!(matches!(e.illegal, Illegal::UnknownLocation(_)));
        let e = bad(&["Step 1. MOVE to the bowl. (ACTION: MOVE | TARGET: RED BOWL)"]);
        assert!(matches!(e.illegal, Illegal::UnknownAction(_)));
        let e = bad(&["Step 1. PICK up the bowl. (ACTION: PICK | TARGET: RED BOWL)"]);
        assert!(matches!(e.illegal, Illegal::PickBowl(_)));
        let e = bad(&[
            "Step 1. PICK up the BLUE CUBE. (ACTION: PICK | TARGET: BLUE CUBE)",
            "Step 2. PLACE it. (ACTION: PLACE | TARGET: ON TOP OF THE RED SQUARE BLOCK)",
            "Step 3. PICK up the RED SQUARE BLOCK. (ACTION: PICK | TARGET: RED SQUARE BLOCK)",
        ]);
        assert!(matches!(e.illegal, Illegal::Covered { .. }));
        let e = bad(&[
            "Step 1. PICK up the BLUE CUBE. (ACTION: PICK | TARGET: BLUE CUBE)",
            "Step 2. PLACE it. (ACTION: PLACE | TARGET: NEXT TO THE BLUE CUBE)",
        ]);
        assert!(matches!(e.illegal, Illegal::OnItself(_)));
    }

    #[test]
    fn canonical_steps_parse_back() {
        let o = red_sq();
        for t in Region::ALL
            .into_iter()
            .map(Target::Region)
            .chain([Target::RowStart, Target::On(Obj::cube(Colour::Blue))])
        {
            let s = place_step(2, o, t);
            let back = parse_step(&s.line()).unwrap();
            assert_eq!(back, s);
            assert_eq!(Target::parse(&back.targets[0]), Some(t));
        }
        assert_eq!(
            place_step(2, o, Target::Region(Region::TopLeft)).line(),
            "Step 2. PLACE the red square block in the TOP LEFT CORNER of the table. (ACTION: PLACE | TARGET: TOP LEFT CORNER)"
        );
        assert_eq!(
            place_step(4, o, Target::Region(Region::Bottom)).line(),
            "Step 4. PLACE the red square block at the BOTTOM of the table. (ACTION: PLACE | TARGET: BOTTOM OF THE TABLE)"
        );
        assert_eq!(
            pick_step(1, o).line(),
            "Step 1. PICK up the RED SQUARE BLOCK. (ACTION: PICK | TARGET: RED SQUARE BLOCK)"
        );
    }
}
