//! Grounded decoding: a planner may only name objects that are on the table.
//!
//! The prompt lists the objects in front of the robot (`Objects= [...]`).
//! While a plan is generated, every object mention is checked word by word
//! (case-insensitive) against those names:
//!
//! - a word that starts only names of objects *not* on the table (known
//!   from the model's object vocabulary, `objects.json` written by
//!   `corplex train`) cannot be generated;
//! - once the last words are a proper prefix of table object names, the
//!   next word must continue one of them (after `red` on a table holding a
//!   red cube and a red star block: `cube` or `star`, then `block`).
//!
//! - where a domain knows its actions ([`Affordance`]: the tabletop world
//!   simulates the plan so far), a mention must also name an object the
//!   step can legally act on: not a bowl or a covered block for `PICK`, the
//!   held object after `PLACE the`, not the held object as where it goes.
//!
//! This is the grounding of Grounded Decoding (Huang et al., NeurIPS 2023,
//! arXiv:2303.00855) reduced to its symbolic core: the model still chooses
//! which object, in which order and where; the mask only removes
//! continuations that would name something absent. Tokens are judged as whole words (a leading space and
//! letters); a tokenizer that splits object words into pieces is checked
//! on the pieces it writes as word starts only.

use std::collections::{BTreeSet, HashSet};
use std::sync::Arc;

use crate::error::Result;
use crate::lm::tokenizer::Bpe;

/// A token's word: its lowercase letters, when the token is a whole word
/// (optionally after one leading space).
fn word_of(text: &str) -> Option<String> {
    let w = text.strip_prefix(' ').unwrap_or(text);
    (!w.is_empty() && w.chars().all(|c| c.is_ascii_alphabetic())).then(|| w.to_ascii_lowercase())
}

/// Lowercase words of an object name.
fn name_words(name: &str) -> Vec<String> {
    name.split_whitespace()
        .map(|w| w.to_ascii_lowercase())
        .collect()
}

/// The token table a constraint reads: each id's word, if it is one.
#[derive(Debug, Clone)]
pub struct TokenWords {
    words: Vec<Option<String>>,
    texts: Vec<String>,
}

impl TokenWords {
    /// Decode every id of the tokenizer once.
    pub fn new(tok: &Bpe) -> Result<TokenWords> {
        let n = tok.vocab_size();
        let mut words = Vec::with_capacity(n);
        let mut texts = Vec::with_capacity(n);
        for id in 0..n as u32 {
            let t = tok.decode(&[id]).unwrap_or_default();
            words.push(word_of(&t));
            texts.push(t);
        }
        Ok(TokenWords { words, texts })
    }

    /// The text of one id.
    pub fn text(&self, id: u32) -> &str {
        self.texts
            .get(id as usize)
            .map(String::as_str)
            .unwrap_or("")
    }
}

/// A mention of a table object that a plan is writing, as a domain's
/// affordances see it (see [`Affordance`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mention {
    /// Indices into the prompt's table objects that the mention may name.
    pub allowed: Vec<usize>,
    /// The mention's words written so far (lowercase).
    pub said: Vec<String>,
    /// Whether the mention must be an object from its first word (after
    /// `in the`, a region may follow instead: then only a mention already
    /// begun is held to `allowed`).
    pub object_only: bool,
}

/// What a domain knows about the actions a plan may take next: given the
/// plan written so far, which table objects the mention being written may
/// name (a world simulator's legality, e.g. no picking what is held or
/// fixed, no placing an object on itself). `None`: no opinion, and the
/// table-only grounding applies.
pub trait Affordance: Send + Sync {
    /// The mention `generated` ends in, if the domain restricts it.
    fn mention(&self, generated: &str) -> Option<Mention>;
}

/// What may follow the words `said` of a mention, given candidate names.
enum Next {
    /// The words that continue some name.
    Words(HashSet<String>),
    /// `said` is a whole name: the mention may end.
    Complete,
    /// No name begins with `said`.
    NoMatch,
}

fn next_words<'a>(names: impl Iterator<Item = &'a Vec<String>>, said: &[String]) -> Next {
    let k = said.len();
    let mut next = HashSet::new();
    for n in names.filter(|n| !n.is_empty()) {
        if n.len() >= k && n[..k] == *said {
            match n.get(k) {
                Some(w) => {
                    next.insert(w.clone());
                }
                None => return Next::Complete,
            }
        }
    }
    if next.is_empty() {
        Next::NoMatch
    } else {
        Next::Words(next)
    }
}

/// The grounding constraint of one prompt.
#[derive(Clone)]
pub struct Grounding {
    names: Vec<Vec<String>>,
    banned: Vec<u32>,
    longest: usize,
    affordance: Option<Arc<dyn Affordance>>,
}

impl std::fmt::Debug for Grounding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Grounding")
            .field("names", &self.names)
            .field("banned", &self.banned.len())
            .field("affordance", &self.affordance.is_some())
            .finish()
    }
}

impl Grounding {
    /// For a table of `objects`, knowing the model's object vocabulary
    /// `universe` (may be empty: then only mentions already begun are
    /// completed to table objects).
    pub fn new(objects: &[String], universe: &[String], words: &TokenWords) -> Grounding {
        // one entry per object (indices are the affordances'), empty
        // names never match
        let names: Vec<Vec<String>> = objects.iter().map(|o| name_words(o)).collect();
        let table_firsts: HashSet<&str> = names
            .iter()
            .filter_map(|n| n.first().map(String::as_str))
            .collect();
        let absent_firsts: BTreeSet<String> = universe
            .iter()
            .map(|o| name_words(o))
            .filter_map(|w| w.into_iter().next())
            .filter(|w| !table_firsts.contains(w.as_str()))
            .collect();
        let banned = words
            .words
            .iter()
            .enumerate()
            .filter(|(_, w)| w.as_ref().is_some_and(|w| absent_firsts.contains(w)))
            .map(|(i, _)| i as u32)
            .collect();
        let longest = names.iter().map(Vec::len).max().unwrap_or(0);
        Grounding {
            names,
            banned,
            longest,
            affordance: None,
        }
    }

    /// Also hold mentions to a domain's affordances (the indices it
    /// returns are into the `objects` given to [`Grounding::new`]).
    pub fn with_affordance(mut self, a: Option<Arc<dyn Affordance>>) -> Grounding {
        self.affordance = a;
        self
    }

    /// The next words the domain allows, when it has an opinion.
    fn afforded(&self, generated: &str) -> Option<HashSet<String>> {
        let m = self.affordance.as_ref()?.mention(generated)?;
        if m.said.is_empty() && !m.object_only {
            return None;
        }
        let allowed = m.allowed.iter().filter_map(|&i| self.names.get(i));
        match next_words(allowed, &m.said) {
            Next::Words(w) => Some(w),
            // a whole allowed name (the mention may end here), or none fits
            Next::Complete | Next::NoMatch => None,
        }
    }

    /// Mask `logits` (−∞ on forbidden ids) for the next token after
    /// `generated` (the text written so far).
    pub fn mask(&self, generated: &str, words: &TokenWords, logits: &mut [f32]) {
        for &id in &self.banned {
            if let Some(l) = logits.get_mut(id as usize) {
                *l = f32::NEG_INFINITY;
            }
        }
        let Some(next) = self
            .afforded(generated)
            .or_else(|| self.continuations(generated))
        else {
            return;
        };
        let ok = |i: usize| {
            words.words[i]
                .as_ref()
                .is_some_and(|w| words.texts[i].starts_with(' ') && next.contains(w))
        };
        // A vocabulary without the next word as one token: leave it be.
        if !(0..logits.len().min(words.words.len())).any(ok) {
            return;
        }
        for (i, l) in logits.iter_mut().enumerate() {
            if i >= words.words.len() || !ok(i) {
                *l = f32::NEG_INFINITY;
            }
        }
    }

    /// When `generated` ends inside a mention of table objects (its last
    /// words are a proper prefix of some names and a whole name of none),
    /// the words that may come next.
    fn continuations(&self, generated: &str) -> Option<HashSet<String>> {
        if !generated.ends_with(|c: char| c.is_ascii_alphabetic()) {
            return None;
        }
        // Trailing words joined by single spaces only (punctuation ends a mention).
        let mut tail: Vec<String> = Vec::new();
        let mut rest = generated;
        while tail.len() < self.longest {
            let start = rest
                .char_indices()
                .rev()
                .find(|(_, c)| !c.is_ascii_alphabetic())
                .map(|(i, c)| i + c.len_utf8())
                .unwrap_or(0);
            tail.push(rest[start..].to_ascii_lowercase());
            if start == 0 || !rest[..start].ends_with(' ') {
                break;
            }
            rest = &rest[..start - 1];
            if !rest.ends_with(|c: char| c.is_ascii_alphabetic()) {
                break;
            }
        }
        tail.reverse();
        // The longest tail that begins a table name decides.
        for k in (1..=tail.len()).rev() {
            match next_words(self.names.iter(), &tail[tail.len() - k..]) {
                Next::Words(w) => return Some(w),
                Next::Complete => return None,
                Next::NoMatch => {}
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(words: &[&str]) -> TokenWords {
        TokenWords {
            words: words.iter().map(|t| word_of(t)).collect(),
            texts: words.iter().map(|t| t.to_string()).collect(),
        }
    }

    /// The token texts `g` leaves possible after `text`.
    fn allowed_after<'a>(g: &Grounding, tw: &'a TokenWords, text: &str) -> Vec<&'a str> {
        let mut l = vec![0.0f32; tw.words.len()];
        g.mask(text, tw, &mut l);
        (0..l.len())
            .filter(|&i| l[i].is_finite())
            .map(|i| tw.texts[i].as_str())
            .collect()
    }

    #[test]
    fn mentions_are_completed_to_table_objects_and_absent_ones_banned() {
        let tw = table(&[
            " red", " RED", " green", " cube", " CUBE", " star", " block", " bowl", ".", " the",
        ]);
        let objects = vec!["Red cube".to_string(), "Red star block".to_string()];
        let universe = vec![
            "Red cube".to_string(),
            "Green cube".to_string(),
            "Red star block".to_string(),
        ];
        let g = Grounding::new(&objects, &universe, &tw);
        let allowed = |text: &str| allowed_after(&g, &tw, text);
        // Outside a mention: anything but "green".
        assert_eq!(
            allowed("Step 1. PICK up the"),
            vec![" red", " RED", " cube", " CUBE", " star", " block", " bowl", ".", " the"]
        );
        // After a colour: only the shapes of red objects on the table.
        assert_eq!(
            allowed("Step 1. PICK up the RED"),
            vec![" cube", " CUBE", " star"]
        );
        assert_eq!(allowed("the red star"), vec![" block"]);
        // A whole name: free again (but still no green).
        assert_eq!(allowed("the red cube").len(), 9);
        assert_eq!(allowed("the red star block").len(), 9);
        // Punctuation ends a mention; any text is safe to scan.
        assert_eq!(allowed("the red.").len(), 9);
        assert_eq!(allowed("é red"), vec![" cube", " CUBE", " star"]);
        assert_eq!(allowed("x—").len(), 9);
    }

    /// Allows only table object 1 after "pick up the", any bowl-like
    /// object after "in the" once begun.
    struct OnlySecond;
    impl Affordance for OnlySecond {
        fn mention(&self, generated: &str) -> Option<Mention> {
            let (prefix, object_only) = if generated.contains("pick up the") {
                ("pick up the", true)
            } else {
                ("in the", false)
            };
            let said = generated.split_once(prefix)?.1;
            Some(Mention {
                allowed: vec![1],
                said: said
                    .split_whitespace()
                    .map(str::to_ascii_lowercase)
                    .collect(),
                object_only,
            })
        }
    }

    #[test]
    fn affordances_narrow_mentions_and_fall_back_when_silent() {
        let tw = table(&[" red", " green", " cube", " star", " block", " top", "."]);
        let objects = vec!["Red cube".to_string(), "Red star block".to_string()];
        let g = Grounding::new(&objects, &[], &tw).with_affordance(Some(Arc::new(OnlySecond)));
        let allowed = |text: &str| allowed_after(&g, &tw, text);
        // the mention must start as the allowed object does, and go on as it does
        assert_eq!(allowed("pick up the"), vec![" red"]);
        assert_eq!(allowed("pick up the red"), vec![" star"]);
        assert_eq!(allowed("pick up the red star"), vec![" block"]);
        // whole: free
        assert_eq!(allowed("pick up the red star block").len(), 7);
        // not object-only: free until begun; a region word matches nothing
        // allowed, so the table grounding decides (free here)
        assert_eq!(allowed("in the").len(), 7);
        assert_eq!(allowed("in the top").len(), 7);
        assert_eq!(allowed("in the red"), vec![" star"]);
    }
}
