//! `corplex syntax train|eval|parse|clusters`: training, scoring and
//! running the tagger and parser (the flags are in `cli::syntax`).

use std::io::{BufRead, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::Serialize;

use crate::corpus::{self, CorpusSpec, Item};
use crate::doc::Doc;
use crate::error::{Error, Result};
use crate::syntax::clusters::{self, Clusters};
use crate::syntax::command_form::{self, command_form};
use crate::syntax::conllu::{self, Sentence};
use crate::syntax::xpos::{self, XposMap};
use crate::syntax::{models_dir, save, Parser, Pipeline, Tagger};

/// What `corplex syntax clusters` induces word classes from, and how many.
#[derive(Debug, Clone)]
pub struct ClustersConfig {
    /// Corpora (`[NAME=]PATH[#FIELD]`), tokenized and sentence-split by corplex.
    pub specs: Vec<String>,
    /// CoNLL-U files whose word forms are used as they are (repeatable).
    pub conllu: Vec<PathBuf>,
    /// Output TSV (`word, coarse, fine`).
    pub out: PathBuf,
    /// Coarse class count.
    pub coarse: usize,
    /// Fine class count.
    pub fine: usize,
    /// Words seen fewer times get no class.
    pub min_count: u32,
    /// Most passes of the exchange algorithm per clustering.
    pub iterations: usize,
    /// Ambiguity classes from the tags of the `conllu` files instead
    /// ([`clusters::from_tags`]), a tag kept at this share of a word's
    /// occurrences.
    pub from_tags: Option<f64>,
}

/// Which model to train.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Which {
    /// The POS tagger.
    Tagger,
    /// The dependency parser.
    Parser,
    /// The transformer tagger and biaffine parser (`--syntax accurate`).
    Accurate,
}

crate::named::command_names!(Which, "model", {
    Tagger => "tagger", "The POS tagger",
    Parser => "parser", "The dependency parser",
    Accurate => "accurate", "The MiniLM tagger and biaffine parser of --syntax accurate",
});

/// What `corplex syntax train` trains, on which data, with which settings.
#[derive(Debug, Clone)]
pub struct TrainConfig {
    /// tagger or parser.
    pub which: Which,
    /// Training CoNLL-U files, read in order into one training set. Files
    /// without XPOS get derived tags ([`crate::syntax::xpos`]).
    pub train: Vec<PathBuf>,
    /// Development CoNLL-U files, one dev set (scored after every epoch;
    /// the best epoch is kept).
    pub dev: Vec<PathBuf>,
    /// Also train on a command-form copy ([`fn@command_form`]) of every
    /// training sentence that the transform changes.
    pub command_form_copies: bool,
    /// Output model file.
    pub out: PathBuf,
    /// Epochs.
    pub epochs: usize,
    /// Shuffling seed.
    pub seed: u64,
    /// Parser only: the tagger whose predicted tags the parser trains on
    /// (jackknifed over `--folds` folds of the training set).
    pub tagger: Option<PathBuf>,
    /// Parser only: folds for jackknifed training tags (0 = gold tags).
    pub folds: usize,
    /// Tagger epochs for each jackknife fold.
    pub fold_epochs: usize,
    /// Drop averaged weights smaller than this (model size).
    pub prune: f32,
    /// Word classes (`syntax clusters`) for the cluster features; the model
    /// stores them. Parser: also used by the jackknife taggers.
    pub clusters: Option<PathBuf>,
    /// Parser only: give the parser cluster features too (by default only
    /// the jackknife taggers use `--clusters`; with classes induced from
    /// EWT alone they cost 0.08 dev UAS).
    pub parser_clusters: bool,
}

/// What `corplex syntax eval` scores, with which models.
#[derive(Debug, Clone)]
pub struct EvalConfig {
    /// Gold CoNLL-U (its tokens are used; tags and trees are predicted).
    pub conllu: PathBuf,
    /// Models folder (default: $CORPLEX_MODELS, else the crate's models/).
    pub models: Option<PathBuf>,
    /// Also write the predictions as CoNLL-U: the gold file with UPOS,
    /// XPOS, HEAD and DEPREL predicted (DEPS cleared), for error analysis.
    pub out: Option<PathBuf>,
    /// Score the treebank in command form ([`fn@command_form`]): forms
    /// lowercased, sentence-final punctuation that heads nothing removed.
    pub command_form: bool,
    /// Which syntax pipeline (`--syntax`).
    pub syntax: crate::syntax::PipelineChoice,
}

/// What `corplex syntax parse` reads and where it writes.
#[derive(Debug, Clone)]
pub struct ParseConfig {
    /// Corpora (`[NAME=]PATH[#FIELD]`); without any, lines are read from stdin.
    pub specs: Vec<String>,
    /// Output file (default stdout).
    pub out: Option<PathBuf>,
    /// Models folder.
    pub models: Option<PathBuf>,
    /// Which syntax pipeline (`--syntax`).
    pub syntax: crate::syntax::PipelineChoice,
}

fn bar(len: u64, msg: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} ({eta})")
            .expect("static template")
            .progress_chars("=> "),
    );
    pb.set_message(msg.to_string());
    pb
}

/// Tags predicted by taggers trained on the other folds (jackknifing), so
/// the parser trains on tags as noisy as those it will see.
fn jackknife_tags(
    train: &[Sentence],
    fold_key: &[usize],
    clusters: &Clusters,
    folds: usize,
    epochs: usize,
    seed: u64,
) -> Result<Vec<Vec<String>>> {
    if epochs == 0 {
        return Err(Error::Usage("--fold-epochs must be at least 1".into()));
    }
    let mut tags: Vec<Vec<String>> = vec![Vec::new(); train.len()];
    let pb = bar(folds as u64, "jackknife taggers");
    for k in 0..folds {
        let rest: Vec<Sentence> = train
            .iter()
            .enumerate()
            .filter(|(i, _)| fold_key[*i] % folds != k)
            .map(|(_, s)| s.clone())
            .collect();
        let held: Vec<usize> = (0..train.len())
            .filter(|&i| fold_key[i] % folds == k)
            .collect();
        let (t, _) = Tagger::train(
            &rest,
            &[],
            clusters,
            epochs,
            seed + k as u64,
            0.01,
            |_, _| {},
        )?;
        let out: Vec<(usize, Vec<String>)> = held
            .par_iter()
            .map(|&i| {
                let words: Vec<&str> = train[i].words.iter().map(|w| w.form.as_str()).collect();
                (
                    i,
                    t.tag(&words)
                        .into_iter()
                        .map(|c| t.xpos(c).to_string())
                        .collect(),
                )
            })
            .collect();
        for (i, v) in out {
            tags[i] = v;
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    Ok(tags)
}

/// Read the training and dev files of `args`: XPOS derived for the files
/// that have none (learned from the training files that have it), then
/// the command-form copies. Also returns each training sentence's
/// jackknife fold key: its index, or its original's for a copy (a copy
/// is tagged by the fold that never saw its original).
fn read_training(args: &TrainConfig) -> Result<(Vec<Sentence>, Vec<usize>, Vec<Sentence>)> {
    if args.train.is_empty() || args.dev.is_empty() {
        return Err(Error::Usage(
            "give at least one --train and one --dev file".into(),
        ));
    }
    fn read(paths: &[PathBuf]) -> Result<Vec<(&PathBuf, Vec<Sentence>)>> {
        paths
            .iter()
            .map(|p| Ok((p, conllu::read_file(p)?)))
            .collect()
    }
    let mut train = read(&args.train)?;
    let mut dev = read(&args.dev)?;
    let map = XposMap::learn(
        train
            .iter()
            .filter(|(_, s)| !xpos::lacks_xpos(s))
            .flat_map(|(_, s)| s),
    );
    for (p, sents) in train.iter_mut().chain(dev.iter_mut()) {
        if xpos::lacks_xpos(sents) {
            let n = map.apply(sents);
            let words: usize = sents.iter().map(|s| s.words.len()).sum();
            eprintln!(
                "corplex: {} has no XPOS: derived for {n} of {words} words, the rest left unknown",
                p.display()
            );
        }
    }
    let mut train: Vec<Sentence> = train.into_iter().flat_map(|(_, s)| s).collect();
    let mut fold_key: Vec<usize> = (0..train.len()).collect();
    if args.command_form_copies {
        let copies: Vec<(usize, Sentence)> = train
            .iter()
            .enumerate()
            .filter(|(_, s)| command_form::changes(s))
            .map(|(i, s)| (i, command_form(s)))
            .collect();
        eprintln!("corplex: {} command-form copies", copies.len());
        for (i, s) in copies {
            fold_key.push(i);
            train.push(s);
        }
    }
    let dev = dev.into_iter().flat_map(|(_, s)| s).collect();
    Ok((train, fold_key, dev))
}

/// Train the tagger or the parser and save the best epoch
/// (`corplex syntax train`).
pub fn train(args: &TrainConfig) -> Result<()> {
    // settings first: a bad number fails before the corpora are read
    if args.epochs == 0 {
        return Err(Error::Usage("--epochs must be at least 1".into()));
    }
    if args.which == Which::Accurate {
        return Err(Error::Usage(
            "the accurate model trains with crate::syntax::accurate::train::train".into(),
        ));
    }
    if args.which == Which::Parser && args.folds > 1 && args.fold_epochs == 0 {
        return Err(Error::Usage("--fold-epochs must be at least 1".into()));
    }
    let (train, fold_key, dev) = read_training(args)?;
    eprintln!(
        "corplex: {} training and {} dev sentences",
        train.len(),
        dev.len()
    );
    let clusters = match &args.clusters {
        Some(p) => Clusters::read_tsv(p)?,
        None => Clusters::default(),
    };
    let pb = bar(args.epochs as u64, "epochs");
    let t0 = Instant::now();
    match args.which {
        // refused above
        Which::Accurate => {}
        Which::Tagger => {
            let (t, hist) = Tagger::train(
                &train,
                &dev,
                &clusters,
                args.epochs,
                args.seed,
                args.prune,
                |e, secs| {
                    pb.suspend(|| {
                        eprintln!(
                            "epoch {:>2}  train {:.2}  dev UPOS {:.2}  XPOS {:.2}  ({secs:.1}s)",
                            e.epoch, e.train_acc, e.dev_upos, e.dev_xpos
                        )
                    });
                    pb.inc(1);
                },
            )?;
            pb.finish_and_clear();
            save(&args.out, &t)?;
            let best = hist
                .iter()
                .max_by(|a, b| (a.dev_upos + a.dev_xpos).total_cmp(&(b.dev_upos + b.dev_xpos)))
                .expect("epochs");
            eprintln!(
                "corplex: saved {} (epoch {}, dev UPOS {:.2} XPOS {:.2}, {} features, {:.0}s)",
                args.out.display(),
                best.epoch,
                best.dev_upos,
                best.dev_xpos,
                t.n_features(),
                t0.elapsed().as_secs_f64()
            );
        }
        Which::Parser => {
            let tagger_path = args
                .tagger
                .clone()
                .unwrap_or_else(|| models_dir().join("tagger.bin"));
            let tagger: Tagger = crate::syntax::load(&tagger_path)?;
            let parser_clusters = if args.parser_clusters {
                clusters.clone()
            } else {
                Clusters::default()
            };
            let mut train = train;
            if args.folds > 1 {
                let tags = jackknife_tags(
                    &train,
                    &fold_key,
                    &clusters,
                    args.folds,
                    args.fold_epochs,
                    args.seed,
                )?;
                for (s, t) in train.iter_mut().zip(tags) {
                    for (w, x) in s.words.iter_mut().zip(t) {
                        w.xpos = x;
                    }
                }
            }
            let mut dev = dev;
            for s in dev.iter_mut() {
                let words: Vec<&str> = s.words.iter().map(|w| w.form.as_str()).collect();
                let tags: Vec<String> = tagger
                    .tag(&words)
                    .into_iter()
                    .map(|c| tagger.xpos(c).to_string())
                    .collect();
                for (w, x) in s.words.iter_mut().zip(tags) {
                    w.xpos = x;
                }
            }
            let (p, hist) = Parser::train(
                &train,
                &dev,
                &parser_clusters,
                args.epochs,
                args.seed,
                args.prune,
                |e, secs| {
                    pb.suspend(|| {
                        eprintln!(
                            "epoch {:>2}  dev UAS {:.2}  LAS {:.2}  ({secs:.1}s)",
                            e.epoch, e.dev_uas, e.dev_las
                        )
                    });
                    pb.inc(1);
                },
            )?;
            pb.finish_and_clear();
            save(&args.out, &p)?;
            let best = hist
                .iter()
                .max_by(|a, b| (a.dev_uas + a.dev_las).total_cmp(&(b.dev_uas + b.dev_las)))
                .expect("epochs");
            eprintln!(
                "corplex: saved {} (epoch {}, dev UAS {:.2} LAS {:.2}, {} features, {:.0}s)",
                args.out.display(),
                best.epoch,
                best.dev_uas,
                best.dev_las,
                p.n_features(),
                t0.elapsed().as_secs_f64()
            );
        }
    }
    Ok(())
}

/// Scores of `syntax eval`.
#[derive(Debug, Clone, Serialize)]
pub struct EvalScores {
    /// UPOS accuracy.
    pub upos: f64,
    /// XPOS accuracy over the words with a gold XPOS; none (`null` in
    /// JSON) when no word has one, as in UD English-Atis.
    pub xpos: Option<f64>,
    /// Unlabeled attachment score, punctuation included.
    pub uas: f64,
    /// Labeled attachment score (universal relation), punctuation included.
    pub las: f64,
    /// Tokens scored.
    pub tokens: usize,
    /// Tagging + parsing throughput.
    pub tokens_per_sec: f64,
    /// Seconds to load the models.
    pub load_seconds: f64,
    /// Mean sentence depth of the gold trees (`ud` style).
    pub depth_gold_ud: f64,
    /// Mean sentence depth of the parsed trees (`ud` style).
    pub depth_parsed_ud: f64,
    /// Mean sentence depth of the gold trees converted to `spacy` style.
    pub depth_gold_spacy: f64,
    /// Mean sentence depth of the parsed trees converted to `spacy` style.
    pub depth_parsed_spacy: f64,
    /// Mean sentence depth of the gold trees converted to `clearnlp` style.
    pub depth_gold_clearnlp: f64,
    /// Mean sentence depth of the parsed trees converted to `clearnlp` style.
    pub depth_parsed_clearnlp: f64,
}

/// Tag and parse gold-tokenized sentences and score them.
pub fn evaluate(pipe: &Pipeline, sents: &[Sentence]) -> Result<EvalScores> {
    Ok(evaluate_with(pipe, sents)?.0)
}

/// Tag classes and parse of each sentence.
pub type Predictions = Vec<(Vec<u16>, crate::syntax::parser::Parse)>;

/// The gold sentences with the predicted UPOS, XPOS, HEAD and DEPREL
/// (DEPS cleared, as it would not match the predicted tree).
pub fn predicted(pipe: &Pipeline, sents: &[Sentence], parsed: &Predictions) -> Vec<Sentence> {
    sents
        .iter()
        .zip(parsed)
        .map(|(s, (tags, p))| {
            let mut s = s.clone();
            for (i, w) in s.words.iter_mut().enumerate() {
                w.upos = pipe.tagger.upos(tags[i]).to_string();
                w.xpos = pipe.tagger.xpos(tags[i]).to_string();
                let root = p.heads[i] == i;
                w.head = if root { 0 } else { p.heads[i] + 1 };
                w.deprel = if root {
                    "root".to_string()
                } else {
                    pipe.label(p.labels[i]).to_string()
                };
                w.deps = "_".to_string();
            }
            s
        })
        .collect()
}

/// [`evaluate`], also returning the tags and parses.
pub fn evaluate_with(pipe: &Pipeline, sents: &[Sentence]) -> Result<(EvalScores, Predictions)> {
    use crate::syntax::tree::{convert, tree_depth, TreeStyle};
    let t0 = Instant::now();
    let words: Vec<Vec<&str>> = sents
        .iter()
        .map(|s| s.words.iter().map(|w| w.form.as_str()).collect())
        .collect();
    let parsed: Predictions = pipe.predict(&words)?;
    let secs = t0.elapsed().as_secs_f64();
    let mut depth = [0f64; 6];
    for (s, (tags, p)) in sents.iter().zip(&parsed) {
        let gold = s.head_indices();
        let glab: Vec<&str> = s.words.iter().map(|w| w.deprel.as_str()).collect();
        let gx: Vec<&str> = s.words.iter().map(|w| w.xpos.as_str()).collect();
        let gu: Vec<&str> = s.words.iter().map(|w| w.upos.as_str()).collect();
        let plab: Vec<&str> = (0..p.heads.len())
            .map(|i| {
                if p.heads[i] == i {
                    "root"
                } else {
                    pipe.label(p.labels[i])
                }
            })
            .collect();
        let px: Vec<&str> = tags.iter().map(|&t| pipe.tagger.xpos(t)).collect();
        let pu: Vec<&str> = tags.iter().map(|&t| pipe.tagger.upos(t)).collect();
        // (gold, parsed) per style: ud, spacy, clearnlp
        for (k, style) in [TreeStyle::Ud, TreeStyle::Spacy, TreeStyle::Clearnlp]
            .into_iter()
            .enumerate()
        {
            depth[2 * k] += tree_depth(&convert(style, &gold, &glab, &gu, &gx)) as f64;
            depth[2 * k + 1] += tree_depth(&convert(style, &p.heads, &plab, &pu, &px)) as f64;
        }
    }
    let ns = sents.len().max(1) as f64;
    let results: Vec<[usize; 6]> = sents
        .iter()
        .zip(&parsed)
        .map(|(s, (tags, p))| {
            let xpos: Vec<&str> = tags.iter().map(|&t| pipe.tagger.xpos(t)).collect();
            let gold = s.head_indices();
            let (mut u, mut x, mut nx, mut ua, mut la) = (0, 0, 0, 0, 0);
            for (i, w) in s.words.iter().enumerate() {
                u += (pipe.tagger.upos(tags[i]) == w.upos) as usize;
                if !xpos::unknown(&w.xpos) {
                    nx += 1;
                    x += (xpos[i] == w.xpos) as usize;
                }
                if p.heads[i] == gold[i] {
                    ua += 1;
                    let pl = if p.heads[i] == i {
                        "root"
                    } else {
                        pipe.label(p.labels[i])
                    };
                    la += (pl.split(':').next() == w.deprel.split(':').next()) as usize;
                }
            }
            [s.words.len(), u, x, nx, ua, la]
        })
        .collect();
    let sum = |k: usize| results.iter().map(|r| r[k]).sum::<usize>();
    let n = sum(0);
    let pct = |k: usize| 100.0 * sum(k) as f64 / n.max(1) as f64;
    let nx = sum(3);
    let scores = EvalScores {
        upos: pct(1),
        xpos: (nx > 0).then(|| 100.0 * sum(2) as f64 / nx as f64),
        uas: pct(4),
        las: pct(5),
        tokens: n,
        tokens_per_sec: n as f64 / secs,
        load_seconds: 0.0,
        depth_gold_ud: depth[0] / ns,
        depth_parsed_ud: depth[1] / ns,
        depth_gold_spacy: depth[2] / ns,
        depth_parsed_spacy: depth[3] / ns,
        depth_gold_clearnlp: depth[4] / ns,
        depth_parsed_clearnlp: depth[5] / ns,
    };
    Ok((scores, parsed))
}

fn load_pipeline(
    dir: Option<&Path>,
    choice: &crate::syntax::PipelineChoice,
) -> Result<(Pipeline, f64)> {
    let t0 = Instant::now();
    let p = Pipeline::load(&dir.map(Path::to_path_buf).unwrap_or_else(models_dir))?;
    let p = match choice {
        #[cfg(feature = "transformer")]
        crate::syntax::PipelineChoice::Accurate(d) => {
            crate::syntax::accurate::Mapped::attach(p, d)?
        }
        #[cfg(feature = "transformer")]
        crate::syntax::PipelineChoice::Bert(d) => p.with_bert(d)?,
        crate::syntax::PipelineChoice::Perceptron => p,
        #[cfg(not(feature = "transformer"))]
        other => {
            return Err(Error::Usage(format!(
                "--syntax {}: this build has no `transformer` feature",
                other.syntax_name()
            )))
        }
    };
    Ok((p, t0.elapsed().as_secs_f64()))
}

/// The items' texts of corpus specs, in order.
fn read_texts(specs: &[String]) -> Result<Vec<String>> {
    let mut texts = Vec::new();
    for s in specs {
        let spec: CorpusSpec = s.parse()?;
        corpus::read_spec(&spec, &Default::default(), None, &mut |it: Item| {
            texts.push(it.text.to_string());
            Ok(())
        })?;
    }
    Ok(texts)
}

/// Documents per call of [`crate::syntax::Pipeline::annotate_many`] in `syntax parse`.
const PARSE_BATCH_DOCS: usize = 512;

/// Tag and parse text into CoNLL-U, to `out` or stdout
/// (`corplex syntax parse`).
pub fn parse(args: &ParseConfig) -> Result<()> {
    let (pipe, _) = load_pipeline(args.models.as_deref(), &args.syntax)?;
    let mut texts: Vec<String> = Vec::new();
    if args.specs.is_empty() {
        for line in std::io::stdin().lock().lines() {
            let line = line.map_err(|e| Error::Other(format!("stdin: {e}")))?;
            if let Some(t) = corpus::clean(&line) {
                texts.push(t.to_string());
            }
        }
    } else {
        texts = read_texts(&args.specs)?;
    }
    let mut docs: Vec<Doc> = texts.into_par_iter().map(Doc::new).collect();
    if pipe.batches_documents() {
        // the accurate network takes many documents' sentences per batch
        docs.par_chunks_mut(PARSE_BATCH_DOCS)
            .try_for_each(|c| pipe.annotate_many(c, true))?;
    } else {
        docs.par_iter_mut().try_for_each(|d| pipe.annotate(d))?;
    }
    let mut buf = Vec::new();
    {
        let mut w = BufWriter::new(&mut buf);
        for (i, d) in docs.iter().enumerate() {
            crate::syntax::write_doc_conllu(&mut w, d, &pipe, i)
                .map_err(|e| Error::Other(e.to_string()))?;
        }
        w.flush().map_err(|e| Error::Other(e.to_string()))?;
    }
    match &args.out {
        Some(p) => crate::io::write_atomic(p, &buf),
        None => std::io::stdout()
            .write_all(&buf)
            .map_err(|e| Error::Other(e.to_string())),
    }
}

/// Tag and parse gold-tokenized CoNLL-U and score it; with `out`, also
/// write the predictions (`corplex syntax eval`).
pub fn eval(a: &EvalConfig) -> Result<EvalScores> {
    let (pipe, load_s) = load_pipeline(a.models.as_deref(), &a.syntax)?;
    let mut sents = conllu::read_file(&a.conllu)?;
    if a.command_form {
        sents = sents.iter().map(command_form).collect();
    }
    let (mut s, parsed) = evaluate_with(&pipe, &sents)?;
    s.load_seconds = load_s;
    if let Some(out) = &a.out {
        let mut bytes = Vec::new();
        conllu::write(&mut bytes, &predicted(&pipe, &sents, &parsed))
            .map_err(|e| Error::Other(format!("{}: {e}", out.display())))?;
        crate::io::write_atomic(out, &bytes)?;
    }
    Ok(s)
}

/// Induce word classes and write them as TSV (`corplex syntax clusters`).
pub fn induce_clusters(args: &ClustersConfig) -> Result<()> {
    use crate::syntax::tagger::norm;
    let t0 = Instant::now();
    if let Some(share) = args.from_tags {
        if !args.specs.is_empty() || args.conllu.is_empty() {
            return Err(Error::Usage(
                "--from-tags reads tags: give --conllu files and no corpus specs".into(),
            ));
        }
        if !(share > 0.0 && share <= 1.0) {
            return Err(Error::Usage(format!(
                "--from-tags {share}: a share above 0 and at most 1"
            )));
        }
        let mut sents = Vec::new();
        for p in &args.conllu {
            sents.extend(conllu::read_file(p)?);
        }
        let words = sents
            .iter()
            .flat_map(|s| &s.words)
            .map(|w| (norm(&w.form), w.upos.as_str(), w.xpos.as_str()));
        let c = clusters::from_tags(words, args.min_count, share)?;
        c.write_tsv(&args.out)?;
        eprintln!(
            "corplex: wrote {} words ({} UPOS sets, {} XPOS sets) to {} in {:.1}s",
            c.map.len(),
            c.coarse,
            c.fine,
            args.out.display(),
            t0.elapsed().as_secs_f64()
        );
        return Ok(());
    }
    let mut sents: Vec<Vec<String>> = Vec::new();
    for p in &args.conllu {
        for s in conllu::read_file(p)? {
            sents.push(s.words.iter().map(|w| norm(&w.form)).collect());
        }
    }
    let texts = read_texts(&args.specs)?;
    let from_text: Vec<Vec<Vec<String>>> = texts
        .into_par_iter()
        .map(|t| {
            let d = Doc::new(t);
            d.sents
                .iter()
                .map(|&(a, b)| (a..b).map(|i| norm(d.token_text(i as usize))).collect())
                .collect()
        })
        .collect();
    sents.extend(from_text.into_iter().flatten());
    if sents.is_empty() {
        return Err(Error::Usage(
            "no text: give corpus specs or --conllu files".into(),
        ));
    }
    let tokens: usize = sents.iter().map(Vec::len).sum();
    eprintln!(
        "corplex: {} sentences, {tokens} tokens; inducing {} and {} classes",
        sents.len(),
        args.coarse,
        args.fine
    );
    let opts = clusters::Options {
        coarse: args.coarse,
        fine: args.fine,
        min_count: args.min_count,
        iterations: args.iterations,
    };
    let c = clusters::induce(&sents, &opts)?;
    c.write_tsv(&args.out)?;
    eprintln!(
        "corplex: wrote {} words to {} in {:.1}s",
        c.map.len(),
        args.out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
