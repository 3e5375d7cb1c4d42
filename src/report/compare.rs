//! `corplex compare`: a new dataset beside the reference corpora, with what
//! the usual tools do not give — 95% bootstrap intervals per metric
//! (items resampled, seeded; percentile intervals — for type counts and
//! entropies they describe the resampled statistic, biased low because
//! resamples lose rare types), a Mann–Whitney U test of the depth
//! distributions with its effect size, and the share of the new corpus's
//! tokens unseen in each reference. A reference whose raw data is absent is
//! read from its profile (point values, no interval).

use std::collections::BTreeMap;
use std::path::PathBuf;

use clap::Args;
use rayon::prelude::*;
use rustc_hash::FxHashMap;
use serde::Serialize;

use crate::analyze::Settings;
use crate::corpus::{self, CorpusSpec, Item, ReadOptions};
use crate::doc::Doc;
use crate::error::{Error, Result};
use crate::io::write_atomic;
use crate::metrics::entropy::family;
use crate::metrics::readability::Counts;
use crate::metrics::{Accumulator, Context, Summary};
use crate::report::profile::Profile;
use crate::report::registry::{default_path, Registry};
use crate::report::stats::{bootstrap_ci, mann_whitney, MannWhitney};
use crate::report::tables::Row;
use crate::syntax::tree::tree_depth;

/// `corplex compare`
#[derive(Debug, Args)]
pub struct CompareArgs {
    /// The new corpus: `[NAME=]PATH[,PATH...][#FIELD]`.
    pub spec: String,
    /// Reference ids (comma list; default: every registered corpus).
    #[arg(long, value_delimiter = ',')]
    pub against: Vec<String>,
    /// Data root of the references (else $CORPLEX_DATA, else corpora/data).
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    /// Profiles used when a reference's raw data is absent.
    #[arg(long, default_value = "reports/profiles", value_name = "DIR")]
    pub profiles: PathBuf,
    /// Output folder (CSV, JSON, plots).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Bootstrap resamples.
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..))]
    pub bootstrap: u64,
    /// Bootstrap seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Registry file.
    #[arg(long, value_name = "FILE")]
    pub registry: Option<PathBuf>,
    /// POS tagger: `perceptron` (built in) or `bert:DIR`.
    #[arg(long, default_value = "perceptron", value_name = "T")]
    pub tagger: String,
}

/// Per-item contributions, so metrics can be recomputed on resamples.
#[derive(Debug, Default)]
struct Items {
    sent: Vec<i64>,
    words: Vec<u64>,
    syl: Vec<u64>,
    /// per item: (sentences, Σdepth, Σdepth²)
    depth: Vec<(u64, u64, u64)>,
    /// per item: lowercase token ids (punctuation excluded)
    tokens: Vec<Vec<u32>>,
    /// per item: (family, token id) of tagged family words
    fam: Vec<Vec<(u8, u32)>>,
    vocab: Vec<String>,
    hist: BTreeMap<u32, u64>,
}

fn collect_items(spec: &CorpusSpec, cx: &Context) -> Result<(Items, Summary)> {
    let mut texts = Vec::new();
    corpus::read_spec(spec, &ReadOptions::default(), None, &mut |it: Item| {
        texts.push(it.text.to_string());
        Ok(())
    })?;
    if texts.is_empty() {
        return Err(Error::Usage(format!("{}: no items", spec.name)));
    }
    let pipe = cx
        .pipeline
        .ok_or_else(|| Error::Other("compare needs the syntax models".into()))?;
    let docs: Vec<(Doc, Accumulator)> = texts
        .into_par_iter()
        .map(|t| {
            let mut d = Doc::new(t);
            pipe.annotate(&mut d)?;
            let mut a = Accumulator::default();
            a.add(&d, cx);
            Ok((d, a))
        })
        .collect::<Result<_>>()?;
    let mut total = Accumulator::default();
    let mut ids: FxHashMap<String, u32> = FxHashMap::default();
    let mut it = Items::default();
    for (d, a) in docs {
        let r: &Counts = &a.readability;
        it.sent.push(r.pieces as i64 - r.short_pieces as i64);
        it.words.push(r.words);
        it.syl.push(r.syllables);
        let syn = d.syntax.as_ref().expect("annotated");
        let (mut n, mut s, mut s2) = (0, 0, 0);
        for &(a0, b0) in &d.sents {
            let heads = pipe.sentence_heads(&d, a0 as usize, b0 as usize, cx.tree_style);
            let dep = tree_depth(&heads) as u64;
            n += 1;
            s += dep;
            s2 += dep * dep;
        }
        it.depth.push((n, s, s2));
        let mut toks = Vec::new();
        let mut fam = Vec::new();
        for (i, t) in d.tokens.iter().enumerate() {
            let lower = d.token_text(i).to_lowercase();
            let next = ids.len() as u32;
            let id = *ids.entry(lower.clone()).or_insert_with(|| {
                it.vocab.push(lower);
                next
            });
            if !t.is_punct() {
                toks.push(id);
            }
            if let Some(f) = family(pipe.xpos(syn.tags[i])) {
                fam.push((f as u8, id));
            }
        }
        it.tokens.push(toks);
        it.fam.push(fam);
        total.merge(a);
    }
    it.hist = total.depth.hist.clone();
    Ok((it, total.summary(&spec.name, cx)))
}

const METRICS: [&str; 7] = [
    "kincaid",
    "depth_mean",
    "depth_var",
    "types",
    "entropy_nn",
    "entropy_vb",
    "entropy_ad",
];

fn stat(it: &Items, metric: usize, c: &[u32], scratch: &mut Vec<u32>) -> f64 {
    let w = |i: usize| c[i] as u64;
    match metric {
        0 => {
            let s = (0..c.len())
                .map(|i| it.sent[i] * c[i] as i64)
                .sum::<i64>()
                .max(1) as f64;
            let wd: u64 = (0..c.len()).map(|i| it.words[i] * w(i)).sum();
            let y: u64 = (0..c.len()).map(|i| it.syl[i] * w(i)).sum();
            if wd == 0 {
                0.0
            } else {
                0.39 * wd as f64 / s + 11.8 * y as f64 / wd as f64 - 15.59
            }
        }
        1 | 2 => {
            let (mut n, mut s, mut s2) = (0u64, 0u64, 0u64);
            for (i, &(a, b, d)) in it.depth.iter().enumerate() {
                n += a * w(i);
                s += b * w(i);
                s2 += d * w(i);
            }
            if n == 0 {
                return 0.0;
            }
            let m = s as f64 / n as f64;
            if metric == 1 {
                m
            } else {
                s2 as f64 / n as f64 - m * m
            }
        }
        3 => {
            scratch.clear();
            scratch.resize(it.vocab.len(), 0);
            let mut k = 0;
            for (i, toks) in it.tokens.iter().enumerate() {
                if c[i] > 0 {
                    for &t in toks {
                        if scratch[t as usize] == 0 {
                            scratch[t as usize] = 1;
                            k += 1;
                        }
                    }
                }
            }
            k as f64
        }
        _ => {
            let f = (metric - 4) as u8;
            scratch.clear();
            scratch.resize(it.vocab.len(), 0);
            let mut total = 0u64;
            for (i, fam) in it.fam.iter().enumerate() {
                for &(ff, t) in fam {
                    if ff == f {
                        scratch[t as usize] += c[i];
                        total += w(i);
                    }
                }
            }
            if total == 0 {
                return 0.0;
            }
            let mut cs: Vec<u32> = scratch.iter().copied().filter(|&x| x > 0).collect();
            cs.sort_unstable();
            let h: f64 = cs
                .iter()
                .map(|&x| {
                    let p = x as f64 / total as f64;
                    -p * p.ln()
                })
                .sum();
            if h <= 0.0 {
                0.0
            } else {
                h / std::f64::consts::LN_2
            }
        }
    }
}

/// One corpus of the comparison.
#[derive(Debug, Clone, Serialize)]
pub struct Compared {
    /// Corpus id.
    pub id: String,
    /// Label.
    pub label: String,
    /// `raw` or `profile`.
    pub source: String,
    /// Metric → (value, 95% interval).
    pub metrics: BTreeMap<String, (f64, Option<(f64, f64)>)>,
    /// Depth distribution vs the new corpus (references only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub depth_test: Option<MannWhitney>,
    /// Share of the new corpus's tokens whose type this reference lacks.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unseen_token_share: Option<f64>,
    #[serde(skip)]
    summary: Option<Summary>,
}

fn metric_values(s: &Summary) -> [Option<f64>; 7] {
    [
        s.kincaid,
        s.depth_mean,
        s.depth_var,
        s.types.map(|t| t as f64),
        s.entropy_nn,
        s.entropy_vb,
        s.entropy_ad,
    ]
}

fn with_ci(id: &str, label: &str, it: &Items, s: &Summary, b: usize, seed: u64) -> Compared {
    let n = it.sent.len();
    let vals = metric_values(s);
    let metrics: BTreeMap<String, (f64, Option<(f64, f64)>)> = (0..METRICS.len())
        .into_par_iter()
        .map(|m| {
            let mut scratch = Vec::new();
            // percentile interval; for types and entropies it describes the
            // resampled statistic, which is biased low (resamples lose rare
            // types), so it can lie below the full-corpus value
            let ci = bootstrap_ci(n, b, seed.wrapping_add(m as u64), |c| {
                stat(it, m, c, &mut scratch)
            });
            (
                METRICS[m].to_string(),
                (vals[m].unwrap_or(f64::NAN), Some(ci)),
            )
        })
        .collect();
    Compared {
        id: id.into(),
        label: label.into(),
        source: "raw".into(),
        metrics,
        depth_test: None,
        unseen_token_share: None,
        summary: Some(s.clone()),
    }
}

fn fmt_cell(metric: &str, v: f64, ci: Option<(f64, f64)>) -> String {
    let d = if metric == "types" { 0 } else { 2 };
    match ci {
        Some((lo, hi)) => format!("{v:.d$} [{lo:.d$}, {hi:.d$}]"),
        None => format!("{v:.d$}"),
    }
}

/// Run `corplex compare`.
pub fn run(args: &CompareArgs) -> Result<()> {
    let settings = Settings {
        pipeline: args.tagger.parse()?,
        ..Settings::default()
    };
    let cx = settings.context()?;
    let root = crate::bench::data_root(args.data.as_deref());
    let reg = Registry::load(&args.registry.clone().unwrap_or_else(default_path))?;
    let ids: Vec<String> = if args.against.is_empty() {
        reg.entries.iter().map(|e| e.id.clone()).collect()
    } else {
        args.against.clone()
    };
    let spec: CorpusSpec = args.spec.parse()?;
    let (new_items, new_sum) = collect_items(&spec, &cx)?;
    let mut new_counts: FxHashMap<u32, u64> = FxHashMap::default();
    for toks in &new_items.tokens {
        for &t in toks {
            *new_counts.entry(t).or_default() += 1;
        }
    }
    let new_total: u64 = new_counts.values().sum();
    let mut out = vec![with_ci(
        &spec.name,
        &spec.name,
        &new_items,
        &new_sum,
        args.bootstrap as usize,
        args.seed,
    )];
    for id in &ids {
        let e = reg.get(id).ok_or_else(|| {
            Error::Usage(format!(
                "unknown reference `{id}` (known: {})",
                reg.entries
                    .iter()
                    .map(|e| e.id.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
        })?;
        let (mut c, hist, vocab): (Compared, BTreeMap<u32, u64>, Vec<String>) =
            if e.missing(&root).is_none() {
                let (it, s) = collect_items(&e.resolve(&root)?, &cx)?;
                let c = with_ci(&e.id, &e.label, &it, &s, args.bootstrap as usize, args.seed);
                let vocab = it
                    .tokens
                    .iter()
                    .flatten()
                    .map(|&t| it.vocab[t as usize].clone())
                    .collect::<std::collections::BTreeSet<_>>()
                    .into_iter()
                    .collect();
                (c, it.hist, vocab)
            } else {
                let path = args.profiles.join(format!("{}.json", e.id));
                if !path.is_file() {
                    eprintln!(
                        "corplex: {} ({}) skipped: raw data absent ({}) and no profile at {}",
                        e.label,
                        e.id,
                        e.missing(&root).unwrap_or_default(),
                        path.display()
                    );
                    continue;
                }
                let p = Profile::load(&path)?;
                let s = p.summary(settings.entropy_base, settings.entropy_norm);
                let vals = metric_values(&s);
                let c = Compared {
                    id: e.id.clone(),
                    label: e.label.clone(),
                    source: "profile".into(),
                    metrics: METRICS
                        .iter()
                        .zip(vals)
                        .map(|(m, v)| (m.to_string(), (v.unwrap_or(f64::NAN), None)))
                        .collect(),
                    depth_test: None,
                    unseen_token_share: None,
                    summary: Some(s),
                };
                (c, p.depth_hist.clone(), p.vocabulary.clone())
            };
        c.depth_test = Some(mann_whitney(&new_items.hist, &hist));
        let vocab: std::collections::HashSet<&str> = vocab.iter().map(String::as_str).collect();
        let unseen: u64 = new_counts
            .iter()
            .filter(|(t, _)| !vocab.contains(new_items.vocab[**t as usize].as_str()))
            .map(|(_, n)| n)
            .sum();
        c.unseen_token_share = Some(if new_total == 0 {
            0.0
        } else {
            unseen as f64 / new_total as f64
        });
        out.push(c);
    }
    // terminal table
    let mut t = comfy_table::Table::new();
    t.load_preset(comfy_table::presets::NOTHING);
    let mut header = vec!["metric".to_string()];
    header.extend(out.iter().map(|c| c.label.clone()));
    t.set_header(header);
    for m in METRICS {
        let mut row = vec![m.to_string()];
        row.extend(out.iter().map(|c| {
            let (v, ci) = c.metrics[m];
            fmt_cell(m, v, ci)
        }));
        t.add_row(row);
    }
    let mut row = vec!["depth vs new: MWU p (r)".to_string(), "–".to_string()];
    row.extend(out.iter().skip(1).map(|c| {
        c.depth_test
            .map(|d| format!("{:.2e} ({:+.2})", d.p, d.effect_r))
            .unwrap_or_default()
    }));
    t.add_row(row);
    let mut row = vec!["new tokens unseen here".to_string(), "–".to_string()];
    row.extend(out.iter().skip(1).map(|c| {
        c.unseen_token_share
            .map(|u| format!("{:.1}%", 100.0 * u))
            .unwrap_or_default()
    }));
    t.add_row(row);
    println!("{t}");
    if let Some(dir) = &args.out {
        let mut csv = String::from("corpus,source,metric,value,ci_low,ci_high\n");
        for c in &out {
            for m in METRICS {
                let (v, ci) = c.metrics[m];
                let (lo, hi) = ci
                    .map(|(a, b)| (a.to_string(), b.to_string()))
                    .unwrap_or_default();
                csv.push_str(&format!("{},{},{m},{v},{lo},{hi}\n", c.id, c.source));
            }
        }
        write_atomic(&dir.join("compare.csv"), csv.as_bytes())?;
        let json = serde_json::json!({"new": spec.name, "bootstrap": args.bootstrap, "seed": args.seed, "corpora": out});
        write_atomic(
            &dir.join("compare.json"),
            (serde_json::to_string_pretty(&json).expect("serializable") + "\n").as_bytes(),
        )?;
        let rows: Vec<Row> = out
            .iter()
            .map(|c| Row {
                id: c.id.clone(),
                label: c.label.clone(),
                group: String::new(),
                summary: c.summary.clone().expect("summary"),
            })
            .collect();
        crate::report::write_plots(dir, &rows)?;
    }
    Ok(())
}
