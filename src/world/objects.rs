//! The tabletop's objects: coloured blocks of several shapes, cubes and bowls.

use std::fmt;

/// The four colours of the study's tabletop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Colour {
    /// Red.
    Red,
    /// Yellow.
    Yellow,
    /// Green.
    Green,
    /// Blue.
    Blue,
}

impl Colour {
    /// Every colour, in the study's order.
    pub const ALL: [Colour; 4] = [Colour::Red, Colour::Yellow, Colour::Green, Colour::Blue];

    /// `red`, `yellow`, …
    pub fn lower(self) -> &'static str {
        match self {
            Colour::Red => "red",
            Colour::Yellow => "yellow",
            Colour::Green => "green",
            Colour::Blue => "blue",
        }
    }

    /// The colour named by one lower-case word.
    pub fn parse(word: &str) -> Option<Colour> {
        Colour::ALL.into_iter().find(|c| c.lower() == word)
    }
}

/// The block shapes of the study's tabletop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Shape {
    /// Star.
    Star,
    /// Moon.
    Moon,
    /// Crescent.
    Crescent,
    /// Pentagon.
    Pentagon,
    /// Square.
    Square,
    /// Circle.
    Circle,
    /// Semicircle.
    Semicircle,
}

impl Shape {
    /// Every shape.
    pub const ALL: [Shape; 7] = [
        Shape::Star,
        Shape::Moon,
        Shape::Crescent,
        Shape::Pentagon,
        Shape::Square,
        Shape::Circle,
        Shape::Semicircle,
    ];

    /// `star`, `moon`, …
    pub fn lower(self) -> &'static str {
        match self {
            Shape::Star => "star",
            Shape::Moon => "moon",
            Shape::Crescent => "crescent",
            Shape::Pentagon => "pentagon",
            Shape::Square => "square",
            Shape::Circle => "circle",
            Shape::Semicircle => "semicircle",
        }
    }

    /// The shape named by one lower-case word.
    pub fn parse(word: &str) -> Option<Shape> {
        Shape::ALL.into_iter().find(|s| s.lower() == word)
    }
}

/// What an object is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Kind {
    /// A block of a shape (`Red star block`).
    Block(Shape),
    /// A cube (`Red cube`).
    Cube,
    /// A bowl (`Red bowl`); bowls stay where they are.
    Bowl,
}

/// One object: a colour and a kind. A table holds each object at most once,
/// so the name identifies it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Obj {
    /// The colour.
    pub colour: Colour,
    /// The kind.
    pub kind: Kind,
}

impl Obj {
    /// A block.
    pub fn block(colour: Colour, shape: Shape) -> Obj {
        Obj {
            colour,
            kind: Kind::Block(shape),
        }
    }
    /// A cube.
    pub fn cube(colour: Colour) -> Obj {
        Obj {
            colour,
            kind: Kind::Cube,
        }
    }
    /// A bowl.
    pub fn bowl(colour: Colour) -> Obj {
        Obj {
            colour,
            kind: Kind::Bowl,
        }
    }

    /// Every object of the domain: per colour the blocks of every shape, the
    /// cube and the bowl.
    pub fn universe() -> Vec<Obj> {
        let mut v = Vec::new();
        for c in Colour::ALL {
            for s in Shape::ALL {
                v.push(Obj::block(c, s));
            }
            v.push(Obj::cube(c));
            v.push(Obj::bowl(c));
        }
        v
    }

    /// The key of the canonical table order ([`canonical_order`]).
    pub fn table_key(&self) -> (u8, Colour, Kind) {
        let class = match self.kind {
            Kind::Block(_) => 0,
            Kind::Cube => 1,
            Kind::Bowl => 2,
        };
        (class, self.colour, self.kind)
    }

    /// Whether this is a bowl.
    pub fn is_bowl(&self) -> bool {
        self.kind == Kind::Bowl
    }

    /// The lower-case name: `red star block`, `blue cube`, `green bowl`.
    pub fn lower(&self) -> String {
        match self.kind {
            Kind::Block(s) => format!("{} {} block", self.colour.lower(), s.lower()),
            Kind::Cube => format!("{} cube", self.colour.lower()),
            Kind::Bowl => format!("{} bowl", self.colour.lower()),
        }
    }

    /// The name as the objects list writes it: `Red star block`.
    pub fn name(&self) -> String {
        let l = self.lower();
        let mut c = l.chars();
        match c.next() {
            Some(f) => f.to_ascii_uppercase().to_string() + c.as_str(),
            None => l,
        }
    }

    /// The name as a step target writes it: `RED STAR BLOCK`.
    pub fn upper(&self) -> String {
        self.lower().to_ascii_uppercase()
    }

    /// Parse an object name, case-insensitively and tolerantly: a leading
    /// article is skipped and a block's `block` may be left out
    /// (`the Red Star`, `RED STAR BLOCK`, `red star block`).
    pub fn parse(text: &str) -> Option<Obj> {
        let words = words(text);
        let mut w: Vec<&str> = words.iter().map(String::as_str).collect();
        while let Some(&f) = w.first() {
            if matches!(f, "the" | "a" | "an") {
                w.remove(0);
            } else {
                break;
            }
        }
        let colour = Colour::parse(w.first()?)?;
        match &w[1..] {
            ["cube"] => Some(Obj::cube(colour)),
            ["bowl"] => Some(Obj::bowl(colour)),
            [shape, "block"] | [shape] => Shape::parse(shape).map(|s| Obj::block(colour, s)),
            _ => None,
        }
    }
}

impl fmt::Display for Obj {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name())
    }
}

/// Lower-case words of a text (split on anything but letters and digits).
pub fn words(text: &str) -> Vec<String> {
    text.split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty())
        .map(str::to_lowercase)
        .collect()
}

/// Put a table in the canonical order in which the world lists it: blocks,
/// then cubes, then bowls, each by colour (red, yellow, green, blue) and
/// blocks of a colour by shape. A selector the commands use (`blocks`, the
/// `red blocks`, `cubes`) then picks a contiguous run of the list, and the
/// reference plans move objects in list order.
pub fn canonical_order(table: &mut [Obj]) {
    table.sort_by_key(Obj::table_key);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        let u = Obj::universe();
        assert_eq!(u.len(), 36);
        for o in &u {
            assert_eq!(Obj::parse(&o.name()), Some(*o));
            assert_eq!(Obj::parse(&o.upper()), Some(*o));
            assert_eq!(Obj::parse(&format!("the {}", o.lower())), Some(*o));
        }
        assert_eq!(
            Obj::parse("the Red Star"),
            Some(Obj::block(Colour::Red, Shape::Star))
        );
        assert_eq!(Obj::parse("Yellow sqaure block"), None);
        assert_eq!(Obj::parse("purple cube"), None);
        assert_eq!(Obj::parse("red"), None);
    }
}
