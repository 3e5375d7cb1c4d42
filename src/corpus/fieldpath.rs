//! Dotted field paths into JSON values: `output`, `conversations.0`,
//! `history.*.1`, `*`.
//!
//! Semantics (those of the peers' harness): a name selects an object key,
//! an integer a list element (negative counts from the end), `*` every
//! element or value; at the end of the path a string is one item and a list
//! gives its string elements. `null` and other types give nothing. A name
//! that an object lacks is an error that lists the keys it has.

use serde_json::Value;

/// A parsed field path.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldPath(Vec<String>);

/// A key missing from an object: the key and the keys present.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Missing {
    /// The key asked for.
    pub key: String,
    /// The keys the object has.
    pub available: Vec<String>,
}

impl Missing {
    /// A one-line message.
    pub fn message(&self) -> String {
        format!(
            "no key `{}` in the record (keys: {})",
            self.key,
            if self.available.is_empty() {
                "none".to_string()
            } else {
                self.available.join(", ")
            }
        )
    }
}

impl FieldPath {
    /// Parse `a.b.0`; the empty path selects the value itself.
    pub fn parse(s: Option<&str>) -> FieldPath {
        FieldPath(
            s.map(|s| s.split('.').map(str::to_string).collect())
                .unwrap_or_default(),
        )
    }

    /// Whether the path is empty.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// Push every string the path selects in `v`.
    pub fn select<'v>(&self, v: &'v Value, out: &mut Vec<&'v str>) -> Result<(), Missing> {
        select(v, &self.0, out)
    }
}

fn select<'v>(v: &'v Value, parts: &[String], out: &mut Vec<&'v str>) -> Result<(), Missing> {
    let Some((head, rest)) = parts.split_first() else {
        match v {
            Value::String(s) => out.push(s),
            Value::Array(a) => out.extend(a.iter().filter_map(|x| x.as_str())),
            _ => {}
        }
        return Ok(());
    };
    match v {
        Value::Array(a) if head == "*" => {
            for x in a {
                select(x, rest, out)?;
            }
        }
        Value::Object(m) if head == "*" => {
            for x in m.values() {
                select(x, rest, out)?;
            }
        }
        Value::Array(a) => {
            if let Ok(i) = head.parse::<i64>() {
                let n = a.len() as i64;
                let idx = if i < 0 { n + i } else { i };
                if (0..n).contains(&idx) {
                    select(&a[idx as usize], rest, out)?;
                }
            }
        }
        Value::Object(m) => match m.get(head.as_str()) {
            Some(x) => select(x, rest, out)?,
            None => {
                return Err(Missing {
                    key: head.clone(),
                    available: m.keys().cloned().collect(),
                })
            }
        },
        _ => {}
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn sel(v: &Value, p: &str) -> Vec<String> {
        let mut out = vec![];
        FieldPath::parse(Some(p)).select(v, &mut out).unwrap();
        out.into_iter().map(str::to_string).collect()
    }

    #[test]
    fn paths() {
        let v = json!({"instruction": "a", "input": "", "output": "b", "history": [["u", "v"]], "n": 3});
        assert_eq!(sel(&v, "output"), ["b"]);
        assert_eq!(sel(&v, "*"), ["a", "", "b"]);
        assert_eq!(sel(&v, "history.0.1"), ["v"]);
        assert_eq!(sel(&v, "history.*.0"), ["u"]);
        assert_eq!(sel(&v, "history.-1"), ["u", "v"]);
        assert_eq!(sel(&v, "n"), Vec::<String>::new());
        let err = FieldPath::parse(Some("outptu"))
            .select(&v, &mut vec![])
            .unwrap_err();
        assert_eq!(err.key, "outptu");
        assert!(err
            .message()
            .contains("instruction, input, output, history, n"));
    }
}
