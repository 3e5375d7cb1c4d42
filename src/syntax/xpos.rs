//! PTB tags (XPOS) for treebanks that have none (UD English-Atis), derived
//! from UPOS, FEATS, form and relation.
//!
//! The mapping is learned from the training treebanks that do have XPOS
//! (EWT): for each word the most specific key seen there decides, of
//! `UPOS+FEATS+lowercased form+DEPREL`, `UPOS+FEATS+form`, `UPOS+form`,
//! `UPOS+FEATS` and `UPOS`. When that key's most frequent XPOS covers at least
//! [`UNAMBIGUOUS`] of its occurrences, the word gets it; otherwise the
//! word's XPOS stays `_`, which the tagger's training reads as "unknown":
//! the XPOS half of the decision is learned from the other words only
//! (see [`crate::syntax::Tagger::train`]), and the word counts for no
//! XPOS score. Ties are broken by the tag's name, so the mapping is a
//! function of the data alone.

use rustc_hash::FxHashMap;

use crate::syntax::conllu::{Sentence, Word};

/// Share of a key's occurrences its most frequent XPOS needs for the key
/// to decide a word's XPOS.
pub const UNAMBIGUOUS: f64 = 0.95;

/// Whether a word's XPOS is missing (`_` or empty).
pub fn unknown(xpos: &str) -> bool {
    xpos.is_empty() || xpos == "_"
}

/// Whether no word of `sents` has an XPOS.
pub fn lacks_xpos(sents: &[Sentence]) -> bool {
    sents
        .iter()
        .flat_map(|s| &s.words)
        .all(|w| unknown(&w.xpos))
}

/// Key levels, most specific first.
const LEVELS: usize = 5;

fn keys(w: &Word) -> [String; LEVELS] {
    let form = w.form.to_lowercase();
    [
        format!("{}\t{}\t{form}\t{}", w.upos, w.feats, w.deprel),
        format!("{}\t{}\t{form}", w.upos, w.feats),
        format!("{}\t\t{form}", w.upos),
        format!("{}\t{}", w.upos, w.feats),
        w.upos.clone(),
    ]
}

/// The learned mapping (see the module docs).
#[derive(Debug, Default)]
pub struct XposMap {
    /// Per key level, the decision of each key: `Some(tag)` when
    /// unambiguous, `None` when ambiguous.
    levels: [FxHashMap<String, Option<String>>; LEVELS],
}

impl XposMap {
    /// Learn the mapping from the words of `sents` that have an XPOS.
    pub fn learn<'a>(sents: impl IntoIterator<Item = &'a Sentence>) -> XposMap {
        let mut counts: [FxHashMap<String, FxHashMap<&str, u32>>; LEVELS] = Default::default();
        for s in sents {
            for w in s.words.iter().filter(|w| !unknown(&w.xpos)) {
                for (level, k) in keys(w).into_iter().enumerate() {
                    *counts[level]
                        .entry(k)
                        .or_default()
                        .entry(w.xpos.as_str())
                        .or_default() += 1;
                }
            }
        }
        let levels = counts.map(|level| {
            level
                .into_iter()
                .map(|(k, tags)| {
                    let total: u32 = tags.values().sum();
                    let (best, n) = tags
                        .into_iter()
                        .max_by(|a, b| a.1.cmp(&b.1).then_with(|| b.0.cmp(a.0)))
                        .expect("a key has a tag");
                    let ok = n as f64 >= UNAMBIGUOUS * total as f64;
                    (k, ok.then(|| best.to_string()))
                })
                .collect()
        });
        XposMap { levels }
    }

    /// The derived XPOS of a word: `None` when its most specific known key
    /// is ambiguous or no key is known.
    pub fn derive(&self, w: &Word) -> Option<&str> {
        for (level, k) in keys(w).iter().enumerate() {
            if let Some(d) = self.levels[level].get(k) {
                return d.as_deref();
            }
        }
        None
    }

    /// Give every word of `sents` its derived XPOS (`_` where there is
    /// none); returns how many words got one.
    pub fn apply(&self, sents: &mut [Sentence]) -> usize {
        let mut n = 0;
        for w in sents.iter_mut().flat_map(|s| s.words.iter_mut()) {
            w.xpos = match self.derive(w) {
                Some(x) => {
                    n += 1;
                    x.to_string()
                }
                None => "_".to_string(),
            };
        }
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::syntax::conllu;
    use std::path::Path;

    #[test]
    fn most_specific_key_decides_and_ambiguity_masks() {
        let ewt = "1\tpick\tpick\tVERB\tVB\tVerbForm=Inf\t0\troot\t_\t_\n\
2\tup\tup\tADP\tRP\t_\t1\tcompound:prt\t_\t_\n\
3\tblocks\tblock\tNOUN\tNNS\tNumber=Plur\t1\tobj\t_\t_\n\
4\tup\tup\tADP\tIN\t_\t5\tcase\t_\t_\n\
5\tthere\tthere\tADV\tRB\t_\t1\tadvmod\t_\t_\n\n\
1\tthat\tthat\tPRON\tDT\tPronType=Dem\t0\troot\t_\t_\n\
2\tthat\tthat\tPRON\tWDT\tPronType=Dem\t1\tnsubj\t_\t_\n\n";
        let atis = "1\tput\tput\tVERB\t_\tVerbForm=Inf\t0\troot\t_\t_\n\
2\tup\tup\tADP\t_\t_\t1\tcompound:prt\t_\t_\n\
3\tcups\tcup\tNOUN\t_\tNumber=Plur\t1\tobj\t_\t_\n\
4\tthat\tthat\tPRON\t_\tPronType=Dem\t1\tobj\t_\t_\n\
5\twow\twow\tINTJ\t_\t_\t1\tdiscourse\t_\t_\n\n";
        let ewt = conllu::read(ewt.as_bytes(), Path::new("e")).unwrap();
        let mut atis = conllu::read(atis.as_bytes(), Path::new("a")).unwrap();
        assert!(!lacks_xpos(&ewt) && lacks_xpos(&atis));
        let m = XposMap::learn(&ewt);
        assert_eq!(m.apply(&mut atis), 3);
        let x: Vec<&str> = atis[0].words.iter().map(|w| w.xpos.as_str()).collect();
        // put: UPOS+FEATS; up as a particle: form+relation; cups: UPOS+FEATS;
        // that: PRON+Dem+that is DT once, WDT once (ambiguous); INTJ unseen
        assert_eq!(x, ["VB", "RP", "NNS", "_", "_"]);
    }
}
