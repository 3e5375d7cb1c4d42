//! Phrasings: how each family's commands are worded, and the inverse — a
//! command back to its task.
//!
//! A family has frames (sentence shapes with slots) and verbs; a phrasing
//! is one (frame, verb) pair, named `family/frame/verb`. Rendering fills the
//! slots from a [`Task`]; parsing matches a command against every phrasing's
//! pattern (case-insensitive) and rebuilds the task, so evaluation checks
//! goals from the command text alone.

use std::sync::OnceLock;

use regex::Regex;

use super::objects::{Colour, Obj, Shape};
use super::state::{Region, Target};
use super::task::{Family, Selector, Task};

/// One family's frames and verbs.
struct FamilyText {
    family: Family,
    verbs: &'static [&'static str],
    frames: &'static [(&'static str, &'static str)],
}

const PUT: &[&str] = &["put", "place", "move"];
const ARRANGE: &[&str] = &["arrange", "put", "place"];
const STACK: &[&str] = &["stack", "pile"];
const LINE: &[&str] = &["arrange", "line up", "put"];
const SORT: &[&str] = &["sort", "group", "arrange"];

const TEXTS: &[FamilyText] = &[
    FamilyText {
        family: Family::SameColourBowls,
        verbs: PUT,
        frames: &[
            ("a", "{V} the {sel} in the bowls of the same colour."),
            (
                "b",
                "{V} each of the {sel} into the bowl that matches its colour.",
            ),
            ("c", "{V} the {sel} into the matching coloured bowls."),
            (
                "d",
                "{V} every one of the {sel} in the bowl of its own colour.",
            ),
        ],
    },
    FamilyText {
        family: Family::AllIntoBowl,
        verbs: PUT,
        frames: &[
            ("a", "{V} all the {sel} in the {bowl}."),
            ("b", "{V} every one of the {sel} into the {bowl}."),
            ("c", "{V} each of the {sel} into the {bowl}."),
            ("d", "{V} all of the {sel} inside the {bowl}."),
        ],
    },
    FamilyText {
        family: Family::AllToRegion,
        verbs: PUT,
        frames: &[
            ("a", "{V} all the {sel} to the {region}."),
            ("b", "{V} every one of the {sel} to the {region}."),
            ("c", "{V} each of the {sel} to the {region}."),
            ("d", "{V} all of the {sel} over to the {region}."),
        ],
    },
    FamilyText {
        family: Family::Stack,
        verbs: STACK,
        frames: &[
            ("a", "{V} {list} from the bottom up."),
            ("b", "{V} {list} in that order, starting at the bottom."),
            ("c", "{V} {list} into a tower, bottom to top."),
        ],
    },
    FamilyText {
        family: Family::StackAll,
        verbs: STACK,
        frames: &[
            ("a", "{V} all the {sel} into one tower."),
            ("b", "{V} the {sel} on top of each other."),
            ("c", "{V} all of the {sel} into a single stack."),
        ],
    },
    FamilyText {
        family: Family::Corners,
        verbs: ARRANGE,
        frames: &[
            ("a", "{V} the {sel} in different corners."),
            ("b", "{V} each of the {sel} in its own corner."),
            ("c", "{V} the {sel} in separate corners of the table."),
            ("d", "{V} the {sel} in the corners, one per corner."),
        ],
    },
    FamilyText {
        family: Family::Row,
        verbs: LINE,
        frames: &[
            ("a", "{V} all the {sel} in a row."),
            ("b", "{V} the {sel} in a line."),
            ("c", "{V} the {sel} side by side in a row."),
        ],
    },
    FamilyText {
        family: Family::RowOrder,
        verbs: LINE,
        frames: &[
            ("a", "{V} {list} in a row, in that order."),
            ("b", "{V} {list} in a line in this order."),
            ("c", "{V} {list} in a row from start to end."),
        ],
    },
    FamilyText {
        family: Family::TrafficLight,
        verbs: ARRANGE,
        frames: &[
            ("a", "{V} the {sel} in traffic light order."),
            (
                "b",
                "{V} the {sel} like a traffic light, from top to bottom.",
            ),
            (
                "c",
                "{V} the red, yellow and green {sel} in the order of a traffic light.",
            ),
        ],
    },
    FamilyText {
        family: Family::SortByColour,
        verbs: SORT,
        frames: &[
            ("a", "{V} the blocks by colour, one corner for each colour."),
            ("b", "{V} the blocks by colour into the corners."),
            (
                "c",
                "{V} the blocks so that each colour has its own corner.",
            ),
        ],
    },
    FamilyText {
        family: Family::NextTo,
        verbs: PUT,
        frames: &[
            ("a", "{V} the {obj} next to the {anchor}."),
            ("b", "{V} the {obj} beside the {anchor}."),
            ("c", "{V} the {obj} so that it is next to the {anchor}."),
        ],
    },
    FamilyText {
        family: Family::PlaceOne,
        verbs: PUT,
        frames: &[
            ("a", "{V} the {obj} {target}."),
            ("b", "Pick up the {obj} and {V} it {target}."),
            ("c", "Take the {obj} and {V} it {target}."),
        ],
    },
    FamilyText {
        family: Family::PlaceTwo,
        verbs: PUT,
        frames: &[
            ("a", "{V} the {a} {ra} and the {b} {rb}."),
            ("b", "{V} the {a} {ra}, then the {b} {rb}."),
            ("c", "{V} the {a} {ra} and then the {b} {rb}."),
        ],
    },
];

/// One phrasing: a family's frame with one verb.
#[derive(Debug)]
pub struct Phrasing {
    /// `family/frame/verb`, e.g. `corners/b/arrange`.
    pub id: String,
    /// The family.
    pub family: Family,
    /// The frame's letter.
    pub frame: &'static str,
    /// The verb (lower case).
    pub verb: &'static str,
    text: &'static str,
    regex: Regex,
    slots: Vec<String>,
}

fn alternation<I: IntoIterator<Item = String>>(items: I) -> String {
    let v: Vec<String> = items.into_iter().map(|s| regex::escape(&s)).collect();
    format!("(?:{})", v.join("|"))
}

fn slot_pattern(slot: &str) -> String {
    let colours = alternation(Colour::ALL.iter().map(|c| c.lower().to_string()));
    let shapes = alternation(Shape::ALL.iter().map(|s| s.lower().to_string()));
    let obj = format!("{colours} (?:{shapes} block|cube|bowl)");
    let region = alternation(Region::ALL.iter().map(|r| r.phrase().to_string()));
    let region_target = format!("(?:in|at|on) the {region}");
    match slot {
        "sel" => format!("(?:blocks|cubes|(?:{colours}|{shapes}) blocks)"),
        "bowl" => format!("{colours} bowl"),
        "region" => region,
        "list" => format!("the {obj}(?:, the {obj})* and the {obj}"),
        "target" => format!("(?:in the {colours} bowl|on top of the {obj}|{region_target})"),
        "ra" | "rb" => region_target,
        _ => obj,
    }
}

fn phrasings() -> &'static [Phrasing] {
    static P: OnceLock<Vec<Phrasing>> = OnceLock::new();
    P.get_or_init(|| {
        let slot_re = Regex::new(r"\{([a-zA-Z]+)\}").expect("slot regex");
        let mut out = Vec::new();
        for ft in TEXTS {
            for &(frame, text) in ft.frames {
                for &verb in ft.verbs {
                    let mut pat = String::from("(?i)^");
                    let mut slots = Vec::new();
                    let mut last = 0;
                    for m in slot_re.captures_iter(text) {
                        let whole = m.get(0).expect("match");
                        pat.push_str(&regex::escape(&text[last..whole.start()]));
                        let name = &m[1];
                        if name == "V" {
                            pat.push_str(&regex::escape(verb));
                        } else {
                            pat.push_str(&format!("({})", slot_pattern(name)));
                            slots.push(name.to_string());
                        }
                        last = whole.end();
                    }
                    let tail = text[last..].trim_end_matches('.');
                    pat.push_str(&regex::escape(tail));
                    pat.push_str(r"\.?$");
                    out.push(Phrasing {
                        id: format!("{}/{frame}/{}", ft.family.name(), verb.replace(' ', "-")),
                        family: ft.family,
                        frame,
                        verb,
                        text,
                        regex: Regex::new(&pat).expect("phrasing regex"),
                        slots,
                    });
                }
            }
        }
        out
    })
}

/// Every phrasing of a family, in a fixed order.
pub fn family_phrasings(f: Family) -> Vec<&'static Phrasing> {
    phrasings().iter().filter(|p| p.family == f).collect()
}

/// Every phrasing of every family.
pub fn all_phrasings() -> &'static [Phrasing] {
    phrasings()
}

/// The phrasing with this id.
pub fn phrasing(id: &str) -> Option<&'static Phrasing> {
    phrasings().iter().find(|p| p.id == id)
}

fn list_text(objs: &[Obj]) -> String {
    let names: Vec<String> = objs.iter().map(|o| format!("the {}", o.lower())).collect();
    match names.split_last() {
        Some((last, rest)) if !rest.is_empty() => format!("{} and {last}", rest.join(", ")),
        _ => names.join(""),
    }
}

impl Phrasing {
    /// The command this phrasing gives the task (`None` when the task is of
    /// another family).
    pub fn render(&self, task: &Task) -> Option<String> {
        if task.family() != self.family {
            return None;
        }
        let mut s = self.text.replace("{V}", self.verb);
        let fill = |s: &mut String, slot: &str, v: String| {
            *s = s.replace(&format!("{{{slot}}}"), &v);
        };
        match task {
            Task::SameColourBowls { sel }
            | Task::StackAll { sel }
            | Task::Corners { sel }
            | Task::Row { sel }
            | Task::TrafficLight { sel } => fill(&mut s, "sel", sel.phrase()),
            Task::AllIntoBowl { sel, bowl } => {
                fill(&mut s, "sel", sel.phrase());
                fill(&mut s, "bowl", bowl.lower());
            }
            Task::AllToRegion { sel, region } => {
                fill(&mut s, "sel", sel.phrase());
                fill(&mut s, "region", region.phrase().to_string());
            }
            Task::Stack { order } | Task::RowOrder { order } => {
                fill(&mut s, "list", list_text(order))
            }
            Task::SortByColour => {}
            Task::NextTo { obj, anchor } => {
                fill(&mut s, "obj", obj.lower());
                fill(&mut s, "anchor", anchor.lower());
            }
            Task::PlaceOne { obj, target } => {
                fill(&mut s, "obj", obj.lower());
                fill(&mut s, "target", target.phrase());
            }
            Task::PlaceTwo { a, ra, b, rb } => {
                fill(&mut s, "a", a.lower());
                fill(&mut s, "ra", Target::Region(*ra).phrase());
                fill(&mut s, "b", b.lower());
                fill(&mut s, "rb", Target::Region(*rb).phrase());
            }
        }
        let mut c = s.chars();
        Some(match c.next() {
            Some(f) => f.to_uppercase().collect::<String>() + c.as_str(),
            None => s,
        })
    }

    /// The task of a command in this phrasing.
    pub fn parse(&self, command: &str) -> Option<Task> {
        let norm = command.split_whitespace().collect::<Vec<_>>().join(" ");
        let caps = self.regex.captures(&norm)?;
        let slot = |name: &str| -> Option<&str> {
            let k = self.slots.iter().position(|s| s == name)?;
            caps.get(k + 1).map(|m| m.as_str())
        };
        let obj = |name: &str| slot(name).and_then(Obj::parse);
        let sel = || slot("sel").and_then(Selector::parse);
        let region = |name: &str| match Target::parse(slot(name)?)? {
            Target::Region(r) => Some(r),
            _ => None,
        };
        let list = || -> Option<Vec<Obj>> {
            let text = slot("list")?;
            let mut v = Vec::new();
            for part in text.split(", ").flat_map(|p| p.split(" and ")) {
                v.push(Obj::parse(part)?);
            }
            Some(v)
        };
        let task = match self.family {
            Family::SameColourBowls => {
                let sel = sel()?;
                if matches!(sel, Selector::Colour(_)) {
                    return None;
                }
                Task::SameColourBowls { sel }
            }
            Family::AllIntoBowl => Task::AllIntoBowl {
                sel: sel()?,
                bowl: obj("bowl").filter(Obj::is_bowl)?,
            },
            Family::AllToRegion => Task::AllToRegion {
                sel: sel()?,
                region: region("region")?,
            },
            Family::Stack => Task::Stack { order: list()? },
            Family::StackAll => Task::StackAll { sel: sel()? },
            Family::Corners => Task::Corners { sel: sel()? },
            Family::Row => Task::Row { sel: sel()? },
            Family::RowOrder => Task::RowOrder { order: list()? },
            Family::TrafficLight => {
                let sel = sel()?;
                if !matches!(sel, Selector::Shape(_) | Selector::Cubes) {
                    return None;
                }
                Task::TrafficLight { sel }
            }
            Family::SortByColour => Task::SortByColour,
            Family::NextTo => Task::NextTo {
                obj: obj("obj")?,
                anchor: obj("anchor")?,
            },
            Family::PlaceOne => {
                let target = Target::parse(slot("target")?)?;
                if !matches!(target, Target::Region(_) | Target::In(_) | Target::On(_)) {
                    return None;
                }
                Task::PlaceOne {
                    obj: obj("obj")?,
                    target,
                }
            }
            Family::PlaceTwo => Task::PlaceTwo {
                a: obj("a")?,
                ra: region("ra")?,
                b: obj("b")?,
                rb: region("rb")?,
            },
        };
        Some(task)
    }
}

/// The task and phrasing of a command: the first phrasing (of `family`, when
/// given) whose pattern matches and whose slots name real objects and places.
pub fn parse_command(command: &str, family: Option<Family>) -> Option<(Task, &'static Phrasing)> {
    phrasings()
        .iter()
        .filter(|p| family.is_none_or(|f| p.family == f))
        .find_map(|p| p.parse(command).map(|t| (t, p)))
}
