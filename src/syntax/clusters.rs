//! Word classes for the tagger's cluster features: induced from raw text
//! (below), or the ambiguity classes of tagged text ([`from_tags`]).
//!
//! The predictive exchange algorithm (Uszkoreit & Brants 2008, after Kneser
//! & Ney 1993 and Martin, Liermann & Ney 1998): every word type gets a
//! class, chosen to maximise the likelihood of the text under the model
//! p(wᵢ | wᵢ₋₁) = p(wᵢ | c(wᵢ)) · p(c(wᵢ) | wᵢ₋₁). Up to constants that log
//! likelihood is
//!
//! F = Σ_{v,c} g(N(v, c)) − Σ_c g(N(c)),  g(x) = x·ln x,
//!
//! where N(v, c) counts the bigrams whose first word is v and whose second
//! word is in class c. The algorithm visits the words in order of frequency
//! and moves each to the class that raises F most, until a pass moves
//! (almost) nothing. Two clusterings are kept, a coarse and a fine one, as
//! the tagger's two granularities (the role the bit-string prefixes of
//! Brown clusters play in Koo et al. 2008).
//!
//! Words are keyed by the tagger's normal form (lowercased, digits as 0).
//! Words seen fewer than `min_count` times share one context word and get
//! no class. Visiting order, initial classes and ties are fixed, so the
//! same text gives the same classes.

use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufRead, Write};
use std::path::Path;

use rustc_hash::FxHashMap;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Location, Result};

/// Word → (coarse class, fine class).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Clusters {
    /// Classes of each normalised word.
    pub map: FxHashMap<String, (u16, u16)>,
    /// Number of coarse classes.
    pub coarse: usize,
    /// Number of fine classes.
    pub fine: usize,
}

/// Options of [`induce`].
#[derive(Debug, Clone)]
pub struct Options {
    /// Coarse class count.
    pub coarse: usize,
    /// Fine class count.
    pub fine: usize,
    /// Words seen fewer times get no class.
    pub min_count: u32,
    /// At most this many passes per clustering.
    pub iterations: usize,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            coarse: 64,
            fine: 256,
            min_count: 3,
            iterations: 15,
        }
    }
}

/// Text as word ids: sentences of normalised words.
struct Corpus {
    words: Vec<String>,
    count: Vec<u32>,
    /// Distinct bigrams (previous word, next word) with counts, by next word.
    preds: Vec<Vec<(u32, u32)>>,
}

fn build(sentences: &[Vec<String>], min_count: u32) -> Corpus {
    let mut freq: FxHashMap<&str, u32> = FxHashMap::default();
    for s in sentences {
        for w in s {
            *freq.entry(w.as_str()).or_default() += 1;
        }
    }
    // Ids by descending frequency, then by the word: deterministic.
    let mut kept: Vec<(&str, u32)> = freq
        .iter()
        .filter(|(_, &n)| n >= min_count)
        .map(|(w, &n)| (*w, n))
        .collect();
    kept.sort_unstable_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(b.0)));
    let n_kept = kept.len();
    let mut id: FxHashMap<&str, u32> = FxHashMap::default();
    let mut words = Vec::with_capacity(n_kept + 2);
    let mut count = vec![0u32; n_kept + 2];
    for (i, (w, _)) in kept.iter().enumerate() {
        id.insert(w, i as u32);
        words.push(w.to_string());
    }
    // Two extra context words: sentence boundary and the rare words.
    let (bos, rare) = (n_kept as u32, n_kept as u32 + 1);
    words.push("<s>".into());
    words.push("<rare>".into());
    let mut bigrams: FxHashMap<(u32, u32), u32> = FxHashMap::default();
    for s in sentences {
        let mut prev = bos;
        for w in s {
            let cur = id.get(w.as_str()).copied().unwrap_or(rare);
            count[cur as usize] += 1;
            *bigrams.entry((prev, cur)).or_default() += 1;
            prev = cur;
        }
    }
    let mut preds: Vec<Vec<(u32, u32)>> = vec![Vec::new(); n_kept + 2];
    for (&(p, n), &c) in &bigrams {
        preds[n as usize].push((p, c));
    }
    for p in &mut preds {
        p.sort_unstable();
    }
    Corpus {
        words,
        count,
        preds,
    }
}

#[inline]
fn g(x: f64) -> f64 {
    if x <= 0.0 {
        0.0
    } else {
        x * x.ln()
    }
}

/// One flat clustering of the first `n_words` ids into `k` classes.
fn exchange(c: &Corpus, n_words: usize, k: usize, iterations: usize) -> Vec<u16> {
    let n_ctx = c.words.len();
    // Initial classes: by frequency rank, round robin.
    let mut class: Vec<u16> = (0..n_words).map(|i| (i % k) as u16).collect();
    // N(v, c) dense (context word × class) and N(c).
    let mut nvc = vec![0u32; n_ctx * k];
    let mut nc = vec![0u64; k];
    for (w, &cl) in class.iter().enumerate() {
        nc[cl as usize] += c.count[w] as u64;
        for &(v, n) in &c.preds[w] {
            nvc[v as usize * k + cl as usize] += n;
        }
    }
    let mut delta = vec![0f64; k];
    for _ in 0..iterations {
        let mut moved = 0usize;
        // `w` indexes three arrays (classes, counts, predecessors).
        #[allow(clippy::needless_range_loop)]
        for w in 0..n_words {
            let from = class[w] as usize;
            let nw = c.count[w] as u64;
            let preds = &c.preds[w];
            // Take w out of its class.
            for &(v, n) in preds {
                nvc[v as usize * k + from] -= n;
            }
            nc[from] -= nw;
            // Gain of putting w into each class.
            for (cl, d) in delta.iter_mut().enumerate() {
                *d = -(g((nc[cl] + nw) as f64) - g(nc[cl] as f64));
            }
            for &(v, n) in preds {
                let row = &nvc[v as usize * k..(v as usize + 1) * k];
                let n = n as f64;
                for (d, &m) in delta.iter_mut().zip(row) {
                    let m = m as f64;
                    *d += g(m + n) - g(m);
                }
            }
            let mut best = from;
            for (cl, &d) in delta.iter().enumerate() {
                if d > delta[best] + 1e-9 {
                    best = cl;
                }
            }
            if best != from {
                moved += 1;
            }
            for &(v, n) in preds {
                nvc[v as usize * k + best] += n;
            }
            nc[best] += nw;
            class[w] = best as u16;
        }
        if moved * 1000 < n_words {
            break;
        }
    }
    class
}

/// Ambiguity classes (Ratnaparkhi 1996; Toutanova et al. 2003) from
/// tagged words, each `(normalised form, UPOS, XPOS)`: a word's coarse
/// class is the set of UPOS tags it was seen with, its fine class the set
/// of XPOS tags (an XPOS of `_` counts for UPOS only), each tag kept when
/// it has at least `min_share` of the word's occurrences. Words seen
/// fewer than `min_count` times get no class. Class ids number the
/// distinct sets in sorted order (a set is its sorted tags joined by
/// `|`), so the same words give the same classes.
pub fn from_tags<'a>(
    words: impl IntoIterator<Item = (String, &'a str, &'a str)>,
    min_count: u32,
    min_share: f64,
) -> Result<Clusters> {
    type Counts<'a> = BTreeMap<&'a str, u32>;
    let mut seen: BTreeMap<String, (Counts, Counts)> = BTreeMap::new();
    for (w, upos, xpos) in words {
        let e = seen.entry(w).or_default();
        *e.0.entry(upos).or_default() += 1;
        if xpos != "_" {
            *e.1.entry(xpos).or_default() += 1;
        }
    }
    let set = |c: &Counts| -> String {
        let total: u32 = c.values().sum();
        let kept: Vec<&str> = c
            .iter()
            .filter(|&(_, &n)| n as f64 / total as f64 >= min_share)
            .map(|(t, _)| *t)
            .collect();
        kept.join("|")
    };
    let rows: Vec<(String, String, String)> = seen
        .into_iter()
        .filter(|(w, (u, _))| !w.is_empty() && u.values().sum::<u32>() >= min_count.max(1))
        .map(|(w, (u, x))| {
            let (su, sx) = (set(&u), set(&x));
            (w, su, sx)
        })
        .collect();
    if rows.is_empty() {
        return Err(Error::Usage(format!(
            "no word seen at least {min_count} times: no ambiguity classes"
        )));
    }
    let (coarse, fine): (BTreeSet<&String>, BTreeSet<&String>) = (
        rows.iter().map(|r| &r.1).collect(),
        rows.iter().map(|r| &r.2).collect(),
    );
    if coarse.len().max(fine.len()) > u16::MAX as usize {
        return Err(Error::Usage("more than 65535 tag sets".into()));
    }
    let ids = |sets: BTreeSet<&String>| -> BTreeMap<String, u16> {
        sets.into_iter()
            .enumerate()
            .map(|(i, s)| (s.clone(), i as u16))
            .collect()
    };
    let (coarse, fine) = (ids(coarse), ids(fine));
    let map = rows
        .iter()
        .map(|(w, u, x)| (w.clone(), (coarse[u], fine[x])))
        .collect();
    Ok(Clusters {
        map,
        coarse: coarse.len(),
        fine: fine.len(),
    })
}

/// Induce coarse and fine classes from sentences of normalised words.
pub fn induce(sentences: &[Vec<String>], opts: &Options) -> Result<Clusters> {
    if opts.coarse < 2 || opts.fine < 2 || opts.fine > u16::MAX as usize {
        return Err(Error::Usage(
            "cluster counts must be between 2 and 65535".into(),
        ));
    }
    let c = build(sentences, opts.min_count.max(1));
    let n_words = c.words.len() - 2;
    if n_words < opts.fine {
        return Err(Error::Usage(format!(
            "{n_words} words seen at least {} times: fewer than {} classes",
            opts.min_count, opts.fine
        )));
    }
    let (coarse, fine) = rayon::join(
        || exchange(&c, n_words, opts.coarse, opts.iterations),
        || exchange(&c, n_words, opts.fine, opts.iterations),
    );
    let map = (0..n_words)
        .map(|w| (c.words[w].clone(), (coarse[w], fine[w])))
        .collect();
    Ok(Clusters {
        map,
        coarse: opts.coarse,
        fine: opts.fine,
    })
}

impl Clusters {
    /// Classes of a normalised word.
    pub fn get(&self, norm: &str) -> Option<(u16, u16)> {
        self.map.get(norm).copied()
    }

    /// Write `word<TAB>coarse<TAB>fine` lines (sorted by word) atomically,
    /// after a `# coarse=K fine=K` header.
    pub fn write_tsv(&self, path: &Path) -> Result<()> {
        let mut rows: Vec<(&String, &(u16, u16))> = self.map.iter().collect();
        rows.sort_unstable_by(|a, b| a.0.cmp(b.0));
        let mut out = Vec::new();
        writeln!(out, "# coarse={} fine={}", self.coarse, self.fine).expect("vec write");
        for (w, (a, b)) in rows {
            writeln!(out, "{w}\t{a}\t{b}").expect("vec write");
        }
        crate::io::write_atomic(path, &out)
    }

    /// Read what [`Clusters::write_tsv`] wrote.
    pub fn read_tsv(path: &Path) -> Result<Clusters> {
        let f = crate::corpus::open_file(path)?;
        let mut c = Clusters::default();
        for (i, line) in std::io::BufReader::new(f).lines().enumerate() {
            let line = line.map_err(|e| Error::io(path, e))?;
            let at = |field: &str| {
                Location::file(path)
                    .at_line(i as u64 + 1)
                    .with_field(Some(field))
            };
            if let Some(h) = line.strip_prefix("# ") {
                for kv in h.split_whitespace() {
                    let (k, v) = kv.split_once('=').unwrap_or((kv, ""));
                    let n: usize = v
                        .parse()
                        .map_err(|_| Error::input(at(k), format!("`{kv}`: not a count")))?;
                    match k {
                        "coarse" => c.coarse = n,
                        "fine" => c.fine = n,
                        _ => {}
                    }
                }
                continue;
            }
            let mut parts = line.split('\t');
            let (Some(w), Some(a), Some(b), None) =
                (parts.next(), parts.next(), parts.next(), parts.next())
            else {
                return Err(Error::input(
                    at("line"),
                    "expected word<TAB>coarse<TAB>fine",
                ));
            };
            let class = |s: &str, field: &str, k: usize| -> Result<u16> {
                s.parse::<u16>()
                    .ok()
                    .filter(|&x| (x as usize) < k.max(1))
                    .ok_or_else(|| Error::input(at(field), format!("`{s}`: not a class below {k}")))
            };
            let v = (class(a, "coarse", c.coarse)?, class(b, "fine", c.fine)?);
            c.map.insert(w.to_string(), v);
        }
        if c.map.is_empty() || c.coarse == 0 || c.fine == 0 {
            return Err(Error::input(
                Location::file(path),
                "no `# coarse=K fine=K` header or no words",
            ));
        }
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ambiguity_classes_are_the_tag_sets_above_the_share() {
        let text = "1\tThe\tthe\tDET\tDT\t_\t2\tdet\t_\t_\n\
                    2\trun\trun\tNOUN\tNN\t_\t0\troot\t_\t_\n\n\
                    1\tI\tI\tPRON\tPRP\t_\t2\tnsubj\t_\t_\n\
                    2\trun\trun\tVERB\tVBP\t_\t0\troot\t_\t_\n\n\
                    1\tthe\tthe\tDET\t_\t_\t2\tdet\t_\t_\n\
                    2\tRun\trun\tVERB\tVB\t_\t0\troot\t_\t_\n\n\
                    1\tGo\tgo\tVERB\tVB\t_\t0\troot\t_\t_\n\n\
                    1\tgo\tgo\tVERB\tVB\t_\t0\troot\t_\t_\n\n\
                    1\tthe\tthe\tDET\tDT\t_\t2\tdet\t_\t_\n\
                    2\trun\trun\tVERB\tVB\t_\t0\troot\t_\t_\n\n";
        let sents = crate::syntax::conllu::read(text.as_bytes(), Path::new("t")).unwrap();
        let words = || {
            sents
                .iter()
                .flat_map(|s| &s.words)
                .map(|w| (w.form.to_lowercase(), w.upos.as_str(), w.xpos.as_str()))
        };
        // "run" 4 times: NOUN 1, VERB 3; NN 1, VBP 1, VB 2. "the" 3 times:
        // DET; DT 2 (one `_` counts for UPOS only). "go" twice: VERB, VB.
        // "i" once: below the count.
        let c = from_tags(words(), 2, 0.25).unwrap();
        assert_eq!(c.map.len(), 3);
        // ids number the sets in sorted order: DET < NOUN|VERB < VERB and
        // DT < NN|VB|VBP < VB
        assert_eq!((c.coarse, c.fine), (3, 3));
        assert_eq!(c.get("the"), Some((0, 0)));
        assert_eq!(c.get("run"), Some((1, 1)));
        assert_eq!(c.get("go"), Some((2, 2)));
        assert_eq!(c.get("i"), None);
        // at a share of 0.3, NOUN, NN and VBP (1 in 4 each) drop out of
        // "run", which then has the classes of "go"
        let c = from_tags(words(), 2, 0.3).unwrap();
        assert_eq!((c.coarse, c.fine), (2, 2));
        assert_eq!(c.get("run"), Some((1, 1)));
        assert_eq!(c.get("run"), c.get("go"));
        assert!(from_tags(words(), 5, 0.1).is_err(), "no word seen 5 times");
    }

    #[test]
    fn words_in_the_same_contexts_share_a_class() {
        // Two determiners, two nouns, two verbs in a fixed frame.
        let mut sents = Vec::new();
        for (i, d) in ["the", "a"].iter().enumerate() {
            for (j, n) in ["dog", "cat", "bird"].iter().enumerate() {
                for v in ["runs", "sleeps", "eats"] {
                    for _ in 0..(1 + i + j) {
                        sents.push(vec![d.to_string(), n.to_string(), v.to_string()]);
                    }
                }
            }
        }
        let opts = Options {
            coarse: 3,
            fine: 3,
            min_count: 1,
            iterations: 20,
        };
        let c = induce(&sents, &opts).unwrap();
        let cl = |w: &str| c.get(w).unwrap().1;
        assert_eq!(cl("the"), cl("a"));
        assert_eq!(cl("dog"), cl("cat"));
        assert_eq!(cl("cat"), cl("bird"));
        assert_eq!(cl("runs"), cl("eats"));
        assert_ne!(cl("the"), cl("dog"));
        assert_ne!(cl("dog"), cl("runs"));
        assert_eq!(induce(&sents, &opts).unwrap(), c, "deterministic");
        let dir = std::env::temp_dir().join(format!("corplex-clusters-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("c.tsv");
        c.write_tsv(&p).unwrap();
        assert_eq!(Clusters::read_tsv(&p).unwrap(), c);
        std::fs::write(&p, "# coarse=3 fine=3\ndog\t1\n").unwrap();
        let e = Clusters::read_tsv(&p).unwrap_err().to_string();
        assert!(e.contains("c.tsv:2"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
