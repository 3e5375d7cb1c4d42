//! Command form: a treebank sentence rewritten the way robot commands are
//! written ("pick up the red block and put it in the bowl").
//!
//! [`command_form`] lowercases every FORM (and the `# text =` comment) and
//! drops the sentence-final punctuation: starting from the last word, each
//! word whose UPOS is `PUNCT` and that is the head of no other word is
//! removed, until a word that is not such a punctuation mark is reached
//! (the first word of a sentence is never removed). Nothing else changes:
//! the remaining words keep their ids, heads, labels, tags and features,
//! since a removed word heads nothing. Multiword-token and empty-node lines
//! that touch a removed word are dropped with it. `syntax eval
//! --command-form` scores treebanks in this form, and `syntax train
//! --command-form-copies` adds such copies of the training sentences.

use crate::syntax::conllu::Sentence;

/// How many trailing words of `s` are sentence-final punctuation heading
/// nothing (see the module docs).
fn final_punct(s: &Sentence) -> usize {
    let n = s.words.len();
    let mut keep = n;
    while keep > 1 {
        let i = keep - 1;
        let w = &s.words[i];
        let heads_something = s.words[..keep].iter().any(|o| o.head == i + 1);
        if w.upos != "PUNCT" || heads_something {
            break;
        }
        keep -= 1;
    }
    n - keep
}

/// The first id of a raw multiword-token (`3-4`) or empty-node (`8.1`)
/// line, and its last id (an empty node `8.1` touches word 8 only as its
/// predecessor, so its range is just 8).
fn extra_ids(line: &str) -> Option<(usize, usize)> {
    let id = line.split('\t').next()?;
    if let Some((a, b)) = id.split_once('-') {
        return Some((a.parse().ok()?, b.parse().ok()?));
    }
    let (a, _) = id.split_once('.')?;
    let a = a.parse().ok()?;
    Some((a, a))
}

/// A raw multiword-token or empty-node line with its FORM lowercased.
fn lowercase_form(line: &str) -> String {
    line.split('\t')
        .enumerate()
        .map(|(i, f)| {
            if i == 1 {
                f.to_lowercase()
            } else {
                f.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\t")
}

/// `s` in command form: forms lowercased, sentence-final punctuation that
/// heads nothing removed (see the module docs).
pub fn command_form(s: &Sentence) -> Sentence {
    let drop = final_punct(s);
    let keep = s.words.len() - drop;
    let mut out = s.clone();
    let removed: Vec<String> = out.words.drain(keep..).map(|w| w.form).collect();
    for w in &mut out.words {
        w.form = w.form.to_lowercase();
    }
    // multiword tokens reaching a removed word, and lines after the last kept word
    out.extra
        .retain(|(at, line)| *at <= keep && extra_ids(line).is_some_and(|(_, last)| last <= keep));
    for (_, line) in &mut out.extra {
        *line = lowercase_form(line);
    }
    for c in &mut out.comments {
        if let Some(text) = c.trim_start().strip_prefix("text =") {
            let mut t = text.trim();
            for f in removed.iter().rev() {
                t = t.strip_suffix(f.as_str()).unwrap_or(t).trim_end();
            }
            *c = format!(" text = {}", t.to_lowercase());
        }
    }
    out
}

/// Whether [`command_form`] changes `s` (an uppercase letter, or final
/// punctuation to drop).
pub fn changes(s: &Sentence) -> bool {
    final_punct(s) > 0
        || s.words
            .iter()
            .any(|w| w.form.chars().any(char::is_uppercase))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::syntax::conllu;
    use std::path::Path;

    fn parse(s: &str) -> Vec<Sentence> {
        conllu::read(s.as_bytes(), Path::new("t.conllu")).unwrap()
    }

    #[test]
    fn lowercases_and_drops_final_punct_that_heads_nothing() {
        // "Pick up the block ." plus a closing quote; the quote and the
        // period go, "Pick" becomes "pick"; the ids and tree stay.
        let input = "# sent_id = 1\n# text = Pick up the Block.\"\n\
1\tPick\tpick\tVERB\tVB\tMood=Imp|VerbForm=Fin\t0\troot\t0:root\t_\n\
2\tup\tup\tADP\tRP\t_\t1\tcompound:prt\t1:compound:prt\t_\n\
3\tthe\tthe\tDET\tDT\tDefinite=Def|PronType=Art\t4\tdet\t4:det\t_\n\
4\tBlock\tblock\tNOUN\tNN\tNumber=Sing\t1\tobj\t1:obj\tSpaceAfter=No\n\
5\t.\t.\tPUNCT\t.\t_\t1\tpunct\t1:punct\tSpaceAfter=No\n\
6\t\"\t\"\tPUNCT\t''\t_\t1\tpunct\t1:punct\t_\n\n";
        let expected = "# sent_id = 1\n# text = pick up the block\n\
1\tpick\tpick\tVERB\tVB\tMood=Imp|VerbForm=Fin\t0\troot\t0:root\t_\n\
2\tup\tup\tADP\tRP\t_\t1\tcompound:prt\t1:compound:prt\t_\n\
3\tthe\tthe\tDET\tDT\tDefinite=Def|PronType=Art\t4\tdet\t4:det\t_\n\
4\tblock\tblock\tNOUN\tNN\tNumber=Sing\t1\tobj\t1:obj\tSpaceAfter=No\n\n";
        let s = parse(input);
        assert!(changes(&s[0]));
        let c = command_form(&s[0]);
        let mut out = Vec::new();
        conllu::write(&mut out, std::slice::from_ref(&c)).unwrap();
        assert_eq!(String::from_utf8(out).unwrap(), expected);
        // already in command form: unchanged
        assert!(!changes(&c));
        assert_eq!(command_form(&c), c);
    }

    #[test]
    fn keeps_punct_that_heads_a_word_and_punct_inside() {
        // the final ")" heads "x" (odd, but possible): kept; the comma
        // inside the sentence is not final: kept; a lone "." is kept.
        let input = "1\tGo\tgo\tVERB\tVB\t_\t0\troot\t_\t_\n\
2\t,\t,\tPUNCT\t,\t_\t1\tpunct\t_\t_\n\
3\tnow\tnow\tADV\tRB\t_\t1\tadvmod\t_\t_\n\
4\tx\tx\tX\tFW\t_\t5\tdep\t_\t_\n\
5\t)\t)\tPUNCT\t-RRB-\t_\t1\tpunct\t_\t_\n\n\
1\t.\t.\tPUNCT\t.\t_\t0\troot\t_\t_\n\n\
1-2\tCan't\t_\t_\t_\t_\t_\t_\t_\t_\n\
1\tCa\tcan\tAUX\tMD\t_\t0\troot\t_\t_\n\
2\tn't\tnot\tPART\tRB\t_\t1\tadvmod\t_\t_\n\
3\t!\t!\tPUNCT\t.\t_\t1\tpunct\t_\t_\n\n";
        let s = parse(input);
        let a = command_form(&s[0]);
        let forms: Vec<&str> = a.words.iter().map(|w| w.form.as_str()).collect();
        assert_eq!(forms, ["go", ",", "now", "x", ")"]);
        let b = command_form(&s[1]);
        assert_eq!(b.words.len(), 1);
        assert!(!changes(&s[1]));
        let c = command_form(&s[2]);
        let forms: Vec<&str> = c.words.iter().map(|w| w.form.as_str()).collect();
        assert_eq!(forms, ["ca", "n't"]);
        assert_eq!(
            c.extra,
            [(0, "1-2\tcan't\t_\t_\t_\t_\t_\t_\t_\t_".to_string())],
            "the multiword token 1-2 stays, lowercased"
        );
    }
}
