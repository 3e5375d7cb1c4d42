//! CoNLL-U reading and writing.
//!
//! Multiword token lines (`3-4`) and empty nodes (`8.1`) are kept as raw
//! lines, so a file round-trips; the syntactic words (integer ids) are
//! parsed into [`Word`]s. Errors name the file, line and column.

use std::io::{BufRead, Write};
use std::path::Path;

use crate::error::{Error, Location, Result};

/// One syntactic word (an integer-id line).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Word {
    /// FORM.
    pub form: String,
    /// LEMMA.
    pub lemma: String,
    /// UPOS.
    pub upos: String,
    /// XPOS.
    pub xpos: String,
    /// FEATS.
    pub feats: String,
    /// HEAD: 0 for the root, else the 1-based id of the head.
    pub head: usize,
    /// DEPREL.
    pub deprel: String,
    /// DEPS.
    pub deps: String,
    /// MISC.
    pub misc: String,
}

/// A sentence: comments, words, and the multiword/empty-node lines (with
/// the index of the word they precede).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Sentence {
    /// Comment lines, without the leading `#`.
    pub comments: Vec<String>,
    /// The syntactic words, id = index + 1.
    pub words: Vec<Word>,
    /// Raw multiword-token and empty-node lines, each with the number of
    /// words that precede it.
    pub extra: Vec<(usize, String)>,
}

impl Sentence {
    /// The `# text =` comment, if any.
    pub fn text(&self) -> Option<&str> {
        self.comments
            .iter()
            .find_map(|c| c.trim_start().strip_prefix("text =").map(str::trim))
    }

    /// Heads as 0-based indices, the root pointing at itself.
    pub fn head_indices(&self) -> Vec<usize> {
        self.words
            .iter()
            .enumerate()
            .map(|(i, w)| if w.head == 0 { i } else { w.head - 1 })
            .collect()
    }
}

fn field<'a>(cols: &[&'a str], i: usize, name: &str, loc: &Location) -> Result<&'a str> {
    cols.get(i).copied().ok_or_else(|| {
        Error::input(
            loc.with_field(Some(name)),
            format!("expected 10 tab-separated columns, found {}", cols.len()),
        )
    })
}

/// Read every sentence of a CoNLL-U file.
pub fn read_file(path: &Path) -> Result<Vec<Sentence>> {
    let f = crate::corpus::open_file(path)?;
    read(std::io::BufReader::new(f), path)
}

/// Read sentences from a reader (`path` names it in errors).
pub fn read<R: BufRead>(r: R, path: &Path) -> Result<Vec<Sentence>> {
    let base = Location::file(path);
    let mut out = Vec::new();
    let mut cur = Sentence::default();
    for (n, line) in r.lines().enumerate() {
        let lineno = n as u64 + 1;
        let loc = base.at_line(lineno);
        let line = line.map_err(|e| Error::input(loc.clone(), format!("cannot read: {e}")))?;
        let line = line.trim_end_matches('\r');
        let line = if n == 0 {
            line.trim_start_matches('\u{feff}')
        } else {
            line
        };
        if line.trim().is_empty() {
            if !cur.words.is_empty() {
                out.push(std::mem::take(&mut cur));
            } else {
                cur = Sentence::default();
            }
            continue;
        }
        if let Some(c) = line.strip_prefix('#') {
            cur.comments.push(c.to_string());
            continue;
        }
        let cols: Vec<&str> = line.split('\t').collect();
        let id = cols[0];
        if id.contains('-') || id.contains('.') {
            cur.extra.push((cur.words.len(), line.to_string()));
            continue;
        }
        let idn: usize = id.parse().map_err(|_| {
            Error::input(loc.with_field(Some("ID")), format!("not a word id: `{id}`"))
        })?;
        if idn != cur.words.len() + 1 {
            return Err(Error::input(
                loc.with_field(Some("ID")),
                format!("expected id {}, found {idn}", cur.words.len() + 1),
            ));
        }
        let head_s = field(&cols, 6, "HEAD", &loc)?;
        let head = if head_s == "_" {
            0
        } else {
            head_s.parse().map_err(|_| {
                Error::input(
                    loc.with_field(Some("HEAD")),
                    format!("not a head: `{head_s}`"),
                )
            })?
        };
        cur.words.push(Word {
            form: field(&cols, 1, "FORM", &loc)?.to_string(),
            lemma: field(&cols, 2, "LEMMA", &loc)?.to_string(),
            upos: field(&cols, 3, "UPOS", &loc)?.to_string(),
            xpos: field(&cols, 4, "XPOS", &loc)?.to_string(),
            feats: field(&cols, 5, "FEATS", &loc)?.to_string(),
            head,
            deprel: field(&cols, 7, "DEPREL", &loc)?.to_string(),
            deps: field(&cols, 8, "DEPS", &loc)?.to_string(),
            misc: field(&cols, 9, "MISC", &loc)?.to_string(),
        });
    }
    if !cur.words.is_empty() {
        out.push(cur);
    }
    for (si, s) in out.iter().enumerate() {
        for (i, w) in s.words.iter().enumerate() {
            if w.head > s.words.len() {
                return Err(Error::input(
                    base.at_record(si as u64 + 1).with_field(Some("HEAD")),
                    format!("word {} has head {} beyond the sentence", i + 1, w.head),
                ));
            }
        }
    }
    Ok(out)
}

/// Write sentences in CoNLL-U.
pub fn write<W: Write>(mut w: W, sents: &[Sentence]) -> std::io::Result<()> {
    for s in sents {
        for c in &s.comments {
            writeln!(w, "#{c}")?;
        }
        let mut extra = s.extra.iter().peekable();
        for (i, word) in s.words.iter().enumerate() {
            while let Some((_, line)) = extra.next_if(|(at, _)| *at == i) {
                writeln!(w, "{line}")?;
            }
            writeln!(
                w,
                "{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}",
                i + 1,
                word.form,
                or_blank(&word.lemma),
                or_blank(&word.upos),
                or_blank(&word.xpos),
                or_blank(&word.feats),
                word.head,
                or_blank(&word.deprel),
                or_blank(&word.deps),
                or_blank(&word.misc)
            )?;
        }
        for (_, line) in extra {
            writeln!(w, "{line}")?;
        }
        writeln!(w)?;
    }
    Ok(())
}

fn or_blank(s: &str) -> &str {
    if s.is_empty() {
        "_"
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SAMPLE: &str = "# text = I don't.\n1-2\tI\t_\t_\t_\t_\t_\t_\t_\t_\n1\tI\tI\tPRON\tPRP\t_\t3\tnsubj\t3:nsubj\t_\n2\tdo\tdo\tAUX\tVBP\t_\t3\taux\t3:aux\t_\n3\tn't\tnot\tPART\tRB\t_\t0\troot\t0:root\t_\n3.1\tx\tx\tX\tX\t_\t_\t_\t3:dep\t_\n4\t.\t.\tPUNCT\t.\t_\t3\tpunct\t3:punct\t_\n\n";

    #[test]
    fn round_trip() {
        let s = read(SAMPLE.as_bytes(), Path::new("x.conllu")).unwrap();
        assert_eq!(s.len(), 1);
        assert_eq!(s[0].words.len(), 4);
        assert_eq!(s[0].text(), Some("I don't."));
        assert_eq!(s[0].head_indices(), vec![2, 2, 2, 2]);
        let mut out = Vec::new();
        write(&mut out, &s).unwrap();
        assert_eq!(String::from_utf8(out).unwrap(), SAMPLE);
    }

    #[test]
    fn errors_name_line_and_field() {
        let bad = "1\tI\tI\tPRON\tPRP\t_\tX\tnsubj\t_\t_\n";
        let e = read(bad.as_bytes(), Path::new("b.conllu"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("b.conllu:1") && e.contains("HEAD"), "{e}");
    }
}
