//! Syntax: corplex's own English POS tagger and dependency parser, trained
//! on UD English-EWT and committed under `models/`.
//!
//! Stages: [`tagger`] (XPOS + UPOS) → [`parser`] (heads + UD labels) →
//! [`tree`] (depth, tree styles). [`conllu`] reads and writes treebanks;
//! [`perceptron`] is the shared learner; [`clusters`] induces the word
//! classes the tagger's features use from raw text.

pub mod accurate;
pub mod clusters;
pub mod command_form;
pub mod commands;
pub mod conllu;
pub mod hugebuf;
pub mod parser;
pub mod perceptron;
pub mod tagger;
pub mod tree;
pub mod xpos;

use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::doc::Doc;
use crate::error::{Error, Location, Result};
pub use parser::Parser;
pub use tagger::Tagger;

const MAGIC: &[u8; 8] = b"CORPLEX1";

/// Save a model: magic, then bincode.
pub fn save<T: Serialize>(path: &Path, model: &T) -> Result<()> {
    let mut bytes = MAGIC.to_vec();
    bincode::serialize_into(&mut bytes, model)
        .map_err(|e| Error::Other(format!("cannot encode the model: {e}")))?;
    crate::io::write_atomic(path, &bytes)
}

/// Load a model saved by [`save`]. The file is read whole and decoded
/// from memory (decoding through a buffered reader took a third of the
/// parser's load time).
pub fn load<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let mut f = crate::corpus::open_file(path)?;
    let mut bytes = Vec::new();
    f.read_to_end(&mut bytes).map_err(|e| Error::io(path, e))?;
    let Some(body) = bytes.strip_prefix(MAGIC.as_slice()) else {
        return Err(Error::input(
            Location::file(path),
            "not a corplex model file",
        ));
    };
    bincode::deserialize(body)
        .map_err(|e| Error::input(Location::file(path), format!("corrupt model: {e}")))
}

/// The folder models are loaded from: `$CORPLEX_MODELS`, else the crate's
/// `models/`.
pub fn models_dir() -> PathBuf {
    std::env::var_os("CORPLEX_MODELS")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("models"))
}

/// A tagger and a parser, optionally with a transformer tagger in front.
pub struct Pipeline {
    /// The tagger.
    pub tagger: Tagger,
    /// The parser.
    pub parser: Parser,
    /// A BERT token classifier that replaces the perceptron's tags
    /// (`--tagger bert:DIR`), with each of its labels mapped to the
    /// perceptron's (XPOS, UPOS) class of the same XPOS.
    #[cfg(feature = "transformer")]
    pub bert: Option<(crate::nn::bert::BertPos, Vec<u16>)>,
    /// The `accurate` tagger and parser (`--syntax accurate`), which then
    /// replaces both perceptrons, with its tag pairs and labels mapped to
    /// this pipeline's tag classes and label indices.
    #[cfg(feature = "transformer")]
    pub accurate: Option<accurate::Mapped>,
}

/// Which syntax pipeline a run uses: the built-in perceptrons, or a local
/// Hugging Face BERT token classifier in front of the perceptron parser
/// (`--tagger bert:DIR`). It travels in [`crate::analyze::Settings`].
#[derive(Debug, Clone, PartialEq, Eq, Hash, Default)]
pub enum PipelineChoice {
    /// The perceptron tagger and parser under [`models_dir`].
    #[default]
    Perceptron,
    /// A BERT POS tagger (a Hugging Face token-classification folder) whose
    /// tags feed the perceptron parser.
    Bert(PathBuf),
    /// The `accurate` tagger and parser of a model folder
    /// (`--syntax accurate`, see [`accurate`]).
    Accurate(PathBuf),
}

impl PipelineChoice {
    /// The `--syntax` name of this choice: `fast` or `accurate`.
    pub fn syntax_name(&self) -> &'static str {
        match self {
            PipelineChoice::Accurate(_) => "accurate",
            _ => "fast",
        }
    }
}

impl std::str::FromStr for PipelineChoice {
    type Err = Error;

    /// `perceptron` (or empty) or `bert:DIR`; the folder must hold
    /// `config.json` and `model.safetensors`.
    fn from_str(spec: &str) -> Result<PipelineChoice> {
        match spec {
            "perceptron" | "" => Ok(PipelineChoice::Perceptron),
            s => match s.strip_prefix("bert:") {
                Some(dir) => {
                    let d = PathBuf::from(dir);
                    for f in ["config.json", "model.safetensors"] {
                        if !d.join(f).is_file() {
                            return Err(Error::Usage(format!(
                                "--tagger bert:{dir}: no {f} there (a Hugging Face BERT token-classification folder)"
                            )));
                        }
                    }
                    Ok(PipelineChoice::Bert(d))
                }
                None => Err(Error::Usage(format!(
                    "--tagger `{s}`: expected `perceptron` or `bert:DIR`"
                ))),
            },
        }
    }
}

/// PTB spellings that BERT POS checkpoints use differently from EWT.
#[cfg(feature = "transformer")]
fn xpos_alias(label: &str) -> &str {
    match label {
        "(" => "-LRB-",
        ")" => "-RRB-",
        "\"\"" => "''",
        "HYPH" | "-" => "HYPH",
        other => other,
    }
}

impl Pipeline {
    /// Load `tagger.bin` and `parser.bin` from a folder.
    pub fn load(dir: &Path) -> Result<Pipeline> {
        let (t, p) = rayon::join(
            || load::<Tagger>(&dir.join("tagger.bin")),
            || load::<Parser>(&dir.join("parser.bin")),
        );
        Ok(Pipeline {
            tagger: t?,
            parser: p?,
            #[cfg(feature = "transformer")]
            bert: None,
            #[cfg(feature = "transformer")]
            accurate: None,
        })
    }

    /// Put a BERT POS tagger in front (its tags feed the parser and the
    /// metrics). Labels that are not an XPOS the parser knows are an error.
    #[cfg(feature = "transformer")]
    pub fn with_bert(mut self, dir: &Path) -> Result<Pipeline> {
        let bert = crate::nn::bert::BertPos::load(dir)?;
        let mut map = Vec::new();
        for l in bert.labels() {
            let x = xpos_alias(l);
            let c = self
                .tagger
                .classes
                .iter()
                .position(|(xp, _)| xp == x)
                .ok_or_else(|| {
                    Error::Usage(format!(
                        "{}: label `{l}` is not a Penn Treebank tag the parser knows",
                        dir.join("config.json").display()
                    ))
                })?;
            map.push(c as u16);
        }
        self.bert = Some((bert, map));
        Ok(self)
    }

    /// The pipeline for `choice`, loaded once per process and kept (a cache
    /// keyed by the choice; a failed load is returned, not remembered).
    pub fn cached(choice: &PipelineChoice) -> Result<&'static Pipeline> {
        type Cache = std::sync::Mutex<Vec<(PipelineChoice, &'static Pipeline)>>;
        static CACHE: OnceLock<Cache> = OnceLock::new();
        let cache = CACHE.get_or_init(Default::default);
        let mut held = cache
            .lock()
            .map_err(|_| Error::Other("the syntax model cache is poisoned".into()))?;
        if let Some((_, p)) = held.iter().find(|(c, _)| c == choice) {
            return Ok(p);
        }
        let p = Pipeline::load(&models_dir())
            .map_err(|e| Error::Other(format!("cannot load the syntax models: {e}")))?;
        let p = match choice {
            PipelineChoice::Perceptron => p,
            #[cfg(feature = "transformer")]
            PipelineChoice::Bert(dir) => p.with_bert(dir)?,
            #[cfg(feature = "transformer")]
            PipelineChoice::Accurate(dir) => accurate::Mapped::attach(p, dir)?,
            #[cfg(not(feature = "transformer"))]
            PipelineChoice::Accurate(dir) => {
                return Err(Error::Usage(format!(
                    "--syntax accurate ({}): this build has no `transformer` feature",
                    dir.display()
                )))
            }
            #[cfg(not(feature = "transformer"))]
            PipelineChoice::Bert(dir) => {
                return Err(Error::Usage(format!(
                    "--tagger bert:{}: this build has no `transformer` feature",
                    dir.display()
                )))
            }
        };
        let p: &'static Pipeline = Box::leak(Box::new(p));
        held.push((choice.clone(), p));
        Ok(p)
    }

    /// Tag and parse every sentence of a document, filling its syntax layer.
    pub fn annotate(&self, doc: &mut Doc) -> Result<()> {
        self.annotate_with(doc, true)
    }

    /// Whether [`Pipeline::annotate_many`] is faster than one document at a
    /// time (the accurate pipeline batches sentences across documents).
    pub fn batches_documents(&self) -> bool {
        #[cfg(feature = "transformer")]
        if self.accurate.is_some() {
            return true;
        }
        false
    }

    /// [`Pipeline::annotate_with`] for many documents; the accurate
    /// pipeline runs their sentences through the network together, the
    /// others one document at a time. Results are the same as one by one
    /// up to floating-point rounding of the batch's padding.
    pub fn annotate_many(&self, docs: &mut [Doc], parse: bool) -> Result<()> {
        #[cfg(feature = "transformer")]
        if let Some(acc) = &self.accurate {
            return acc.annotate_many(docs, self);
        }
        docs.iter_mut()
            .try_for_each(|d| self.annotate_with(d, parse))
    }

    /// Tag every sentence of a document and, with `parse`, parse it too;
    /// without, every word is left as its own root (label 0), for metrics
    /// that read only the tags. A BERT tagger's failure is returned.
    pub fn annotate_with(&self, doc: &mut Doc, parse: bool) -> Result<()> {
        #[cfg(feature = "transformer")]
        if let Some(acc) = &self.accurate {
            return acc.annotate(doc, self);
        }
        let n = doc.tokens.len();
        let mut syn = crate::doc::Syntax {
            tags: Vec::with_capacity(n),
            heads: Vec::with_capacity(n),
            labels: Vec::with_capacity(n),
        };
        #[cfg(not(feature = "transformer"))]
        let bert_tags: Option<Vec<Vec<u16>>> = None;
        #[cfg(feature = "transformer")]
        let bert_tags = match self.bert.as_ref() {
            None => None,
            Some((bert, map)) => {
                let sents: Vec<Vec<&str>> = doc
                    .sents
                    .iter()
                    .map(|&(a, b)| {
                        (a as usize..b as usize)
                            .map(|i| doc.token_text(i))
                            .collect()
                    })
                    .collect();
                let t = bert
                    .tag(&sents)
                    .map_err(|e| Error::Other(format!("BERT tagger: {e}")))?;
                Some(
                    t.into_iter()
                        .map(|s| s.into_iter().map(|l| map[l]).collect::<Vec<u16>>())
                        .collect::<Vec<_>>(),
                )
            }
        };
        for (si, &(a, b)) in doc.sents.iter().enumerate() {
            let (a, b) = (a as usize, b as usize);
            let words: Vec<&str> = (a..b).map(|i| doc.token_text(i)).collect();
            let tags = match bert_tags.as_ref().and_then(|t| t.get(si)) {
                Some(t) => t.clone(),
                None => self.tagger.tag(&words),
            };
            let p = parse.then(|| {
                let xpos: Vec<&str> = tags.iter().map(|&t| self.tagger.xpos(t)).collect();
                self.parser.parse(&words, &xpos)
            });
            for (k, &t) in tags.iter().enumerate() {
                syn.tags.push(t);
                syn.heads
                    .push((a + p.as_ref().map_or(k, |p| p.heads[k])) as u32);
                syn.labels.push(p.as_ref().map_or(0, |p| p.labels[k]));
            }
        }
        doc.syntax = Some(syn);
        Ok(())
    }

    /// Heads of sentence `[a, b)` of a parsed document, as indices within
    /// the sentence, in the given tree style.
    pub fn sentence_heads(
        &self,
        doc: &Doc,
        a: usize,
        b: usize,
        style: tree::TreeStyle,
    ) -> Vec<usize> {
        let Some(syn) = &doc.syntax else {
            return (0..b - a).collect();
        };
        let heads: Vec<usize> = (a..b).map(|i| syn.heads[i] as usize - a).collect();
        if style == tree::TreeStyle::Ud {
            return heads;
        }
        let labels: Vec<&str> = (a..b)
            .map(|i| {
                if syn.heads[i] as usize == i {
                    "root"
                } else {
                    self.label(syn.labels[i])
                }
            })
            .collect();
        let xpos: Vec<&str> = (a..b).map(|i| self.xpos(syn.tags[i])).collect();
        let upos: Vec<&str> = (a..b).map(|i| self.upos(syn.tags[i])).collect();
        tree::convert(style, &heads, &labels, &upos, &xpos)
    }

    /// Tag classes and parse of each gold-tokenized sentence (`syntax
    /// eval`): the accurate model when there is one, else the perceptrons.
    pub fn predict(&self, sents: &[Vec<&str>]) -> Result<Vec<(Vec<u16>, parser::Parse)>> {
        #[cfg(feature = "transformer")]
        if let Some(acc) = &self.accurate {
            let fast = acc.wants_fast().then(|| self.predict_fast(sents));
            return acc.predict(sents, fast.as_deref());
        }
        Ok(self.predict_fast(sents))
    }

    /// [`Pipeline::predict`] with the perceptrons, whatever else the
    /// pipeline has (the accurate model's guide).
    pub fn predict_fast(&self, sents: &[Vec<&str>]) -> Vec<(Vec<u16>, parser::Parse)> {
        use rayon::prelude::*;
        sents
            .par_iter()
            .map(|words| {
                let tags = self.tagger.tag(words);
                let xpos: Vec<&str> = tags.iter().map(|&t| self.tagger.xpos(t)).collect();
                let p = self.parser.parse(words, &xpos);
                (tags, p)
            })
            .collect()
    }

    /// The `--syntax` name of this pipeline: `accurate` or `fast`.
    pub fn syntax_name(&self) -> &'static str {
        #[cfg(feature = "transformer")]
        if self.accurate.is_some() {
            return "accurate";
        }
        "fast"
    }

    /// XPOS string of a tag class.
    pub fn xpos(&self, t: u16) -> &str {
        self.tagger.xpos(t)
    }

    /// UPOS string of a tag class.
    pub fn upos(&self, t: u16) -> &str {
        self.tagger.upos(t)
    }

    /// UD label string of a label index.
    pub fn label(&self, l: u16) -> &str {
        &self.parser.labels[l as usize]
    }
}

/// Write a parsed document as CoNLL-U.
pub fn write_doc_conllu<W: Write>(
    w: &mut BufWriter<W>,
    doc: &Doc,
    pipe: &Pipeline,
    doc_id: usize,
) -> std::io::Result<()> {
    let Some(syn) = &doc.syntax else {
        return Ok(());
    };
    for (si, &(a, b)) in doc.sents.iter().enumerate() {
        let (a, b) = (a as usize, b as usize);
        let st = doc.tokens[a].start as usize;
        let en = doc.tokens[b - 1].end as usize;
        writeln!(w, "# sent_id = {}-{}", doc_id + 1, si + 1)?;
        writeln!(w, "# text = {}", doc.text[st..en].replace('\n', " "))?;
        // CoNLL-U allows one root: further roots the greedy parser left
        // attach to the first one as `parataxis`
        let first_root = (a..b).find(|&i| syn.heads[i] as usize == i);
        for i in a..b {
            let h = syn.heads[i] as usize;
            let (head, label) = match (h == i, first_root) {
                (true, Some(r)) if r != i => (r - a + 1, "parataxis"),
                (true, _) => (0, "root"),
                (false, _) => (h - a + 1, pipe.label(syn.labels[i])),
            };
            let misc = if doc.tokens[i].gap == crate::doc::Gap::None && i + 1 < b {
                "SpaceAfter=No"
            } else {
                "_"
            };
            let t = syn.tags[i];
            writeln!(
                w,
                "{}\t{}\t_\t{}\t{}\t_\t{}\t{}\t_\t{}",
                i - a + 1,
                doc.token_text(i),
                pipe.tagger.upos(t),
                pipe.xpos(t),
                head,
                label,
                misc
            )?;
        }
        writeln!(w)?;
    }
    Ok(())
}
