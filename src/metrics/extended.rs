//! The appended metric groups' common pieces: their options, their values
//! (defined, or undefined with a reason — never NaN) and how a summary
//! carries them.
//!
//! The groups [`readability_all`](super::readability_all),
//! [`lexdiv`](super::lexdiv) and [`diversity`](super::diversity) come after
//! the study's fixed columns. Some of their measures depend on the order of
//! the items (moving windows over the joined text, the first 100 words,
//! compression of the whole text), so each item reaches them with a
//! *position key* that sorts in corpus order whatever thread analysed it;
//! a group keeps what it needs per key and finishes in key order.

use std::collections::BTreeMap;

use serde::ser::{Serialize, SerializeMap, Serializer};

/// Options of the appended groups.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ExtOptions {
    /// Sample size N of `types_at_n` (expected types in N tokens).
    pub types_at: u64,
    /// Items up to which pairwise measures (homogenization) are exact;
    /// above it they run on a seeded sample of this many items.
    pub pairs_max: usize,
    /// Seed of every sample the appended groups draw.
    pub seed: u64,
}

impl Default for ExtOptions {
    fn default() -> Self {
        ExtOptions {
            types_at: 1000,
            pairs_max: 500,
            seed: 42,
        }
    }
}

/// One value of an appended column.
#[derive(Debug, Clone, PartialEq)]
pub enum Val {
    /// An integer (counts).
    Int(u64),
    /// A real number (always finite).
    Float(f64),
    /// Undefined here, with the reason (e.g. fewer tokens than a window).
    Undefined(String),
}

impl Val {
    /// A real value, or [`Val::Undefined`] when it is not finite.
    pub fn float(v: f64) -> Val {
        if v.is_finite() {
            Val::Float(v)
        } else {
            Val::Undefined(format!("not a finite number ({v})"))
        }
    }

    /// The value as a number, when defined.
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Val::Int(v) => Some(*v as f64),
            Val::Float(v) => Some(*v),
            Val::Undefined(_) => None,
        }
    }

    /// The value as CSV text: full precision, empty when undefined.
    pub fn csv(&self) -> String {
        match self {
            Val::Int(v) => v.to_string(),
            Val::Float(v) => v.to_string(),
            Val::Undefined(_) => String::new(),
        }
    }

    /// The value for tables: four decimals, `–` when undefined.
    pub fn short(&self) -> String {
        match self {
            Val::Int(v) => v.to_string(),
            Val::Float(v) => format!("{v:.4}"),
            Val::Undefined(_) => "–".into(),
        }
    }
}

/// One appended column of a summary.
#[derive(Debug, Clone, PartialEq)]
pub struct Column {
    /// Column name (as in `metrics.csv`).
    pub name: &'static str,
    /// Its value.
    pub value: Val,
}

impl Column {
    /// A column.
    pub fn new(name: &'static str, value: Val) -> Column {
        Column { name, value }
    }
}

/// The appended columns of one corpus, in group order. In JSON they are
/// keys of the corpus object (`null` when undefined), followed by
/// `"undefined": {column: reason}` when any is undefined.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Extended {
    /// The columns.
    pub columns: Vec<Column>,
}

impl Extended {
    /// Whether there are no appended columns.
    pub fn is_empty(&self) -> bool {
        self.columns.is_empty()
    }

    /// The value of a column.
    pub fn get(&self, name: &str) -> Option<&Val> {
        self.columns
            .iter()
            .find(|c| c.name == name)
            .map(|c| &c.value)
    }

    /// The column names, in order.
    pub fn names(&self) -> Vec<&'static str> {
        self.columns.iter().map(|c| c.name).collect()
    }
}

impl Serialize for Extended {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let undefined: BTreeMap<&str, &str> = self
            .columns
            .iter()
            .filter_map(|c| match &c.value {
                Val::Undefined(why) => Some((c.name, why.as_str())),
                _ => None,
            })
            .collect();
        let mut m = s.serialize_map(None)?;
        for c in &self.columns {
            match &c.value {
                Val::Int(v) => m.serialize_entry(c.name, v)?,
                Val::Float(v) => m.serialize_entry(c.name, v)?,
                Val::Undefined(_) => m.serialize_entry(c.name, &())?,
            }
        }
        if !undefined.is_empty() {
            m.serialize_entry("undefined", &undefined)?;
        }
        m.end()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undefined_values_are_null_with_a_reason() {
        let e = Extended {
            columns: vec![
                Column::new("a", Val::Int(3)),
                Column::new("b", Val::float(f64::NAN)),
                Column::new("c", Val::Float(0.5)),
            ],
        };
        let j = serde_json::to_string(&e).unwrap();
        assert_eq!(
            j,
            r#"{"a":3,"b":null,"c":0.5,"undefined":{"b":"not a finite number (NaN)"}}"#
        );
        assert_eq!(e.get("b").unwrap().csv(), "");
        assert_eq!(e.get("c").unwrap().short(), "0.5000");
        assert_eq!(e.names(), vec!["a", "b", "c"]);
    }
}
