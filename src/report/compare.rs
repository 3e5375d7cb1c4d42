//! `corplex compare`: a new dataset beside the reference corpora, with what
//! the usual tools do not give — 95% bootstrap intervals per metric
//! (items resampled, seeded; percentile intervals — for type counts and
//! entropies they describe the resampled statistic, biased low because
//! resamples lose rare types), a Mann–Whitney U test of the depth
//! distributions with its effect size, and the share of the new corpus's
//! tokens unseen in each reference. A reference whose raw data is absent is
//! read from its profile (point values, no interval).
//!
//! Each corpus is read and analysed by `analyze`'s pipeline
//! ([`analyze_spec_items`]), which keeps only each item's compact
//! statistics ([`ItemTable`]) beside the accumulators: the point values are
//! `analyze`'s, and every resample's are computed by the same formulas.

use std::collections::BTreeMap;
use std::path::PathBuf;

use rayon::prelude::*;
use rustc_hash::FxHashSet;
use serde::Serialize;

use crate::analyze::{analyze_spec_items, Settings};
use crate::corpus::{CorpusSpec, ReadOptions};
use crate::error::{Error, Result};
use crate::io::write_atomic;
use crate::metrics::items::ItemTable;
use crate::metrics::types::lower_key;
use crate::metrics::Summary;
use crate::report::profile::Profile;
use crate::report::registry::{default_path, Registry};
use crate::report::stats::{bootstrap_ci, mann_whitney, MannWhitney};
use crate::report::tables::Row;

/// What `corplex compare` compares, and how.
#[derive(Debug, Clone)]
pub struct CompareConfig {
    /// The new corpus: `[NAME=]PATH[,PATH...][#FIELD]`.
    pub spec: String,
    /// Reference ids (default: every registered corpus).
    pub against: Vec<String>,
    /// Data root of the references (else $CORPLEX_DATA, else corpora/data).
    pub data: Option<PathBuf>,
    /// Profiles used when a reference's raw data is absent.
    pub profiles: PathBuf,
    /// Output folder (CSV, JSON, plots).
    pub out: Option<PathBuf>,
    /// Bootstrap resamples (at least 1).
    pub bootstrap: u64,
    /// Bootstrap seed.
    pub seed: u64,
    /// Registry file.
    pub registry: Option<PathBuf>,
    /// The syntax pipeline.
    pub pipeline: crate::syntax::PipelineChoice,
    /// Reader options for the new corpus (references are read as `report`
    /// reads them).
    pub read: ReadOptions,
}

/// Read and analyse one corpus like `analyze` (same reader options,
/// settings and pipeline), keeping each item's compact statistics.
fn collect_items(
    spec: &CorpusSpec,
    opts: &ReadOptions,
    settings: &Settings,
) -> Result<(ItemTable, Summary)> {
    let (r, table) = analyze_spec_items(spec, opts, settings, true)?;
    if r.skipped > 0 {
        eprintln!(
            "corplex: {}: skipped {} malformed record(s); first at {}",
            spec.name,
            r.skipped,
            r.skipped_at.first().map(String::as_str).unwrap_or("?")
        );
    }
    Ok((table, r.summary))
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

/// Metric `metric` of [`METRICS`] on the multiset of items `w`, by the
/// accumulators' formulas.
fn stat(it: &ItemTable, st: &Settings, metric: usize, w: &[u32], scratch: &mut Vec<u64>) -> f64 {
    match metric {
        0 => it.kincaid(w),
        1 => it.depth_mean_var(w).0,
        2 => it.depth_mean_var(w).1,
        3 => it.types(w, scratch) as f64,
        _ => it.entropy(metric - 4, w, st.entropy_base, st.entropy_norm, scratch),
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

fn with_ci(
    id: &str,
    label: &str,
    it: &ItemTable,
    s: &Summary,
    settings: &Settings,
    b: usize,
    seed: u64,
) -> Compared {
    let n = it.len();
    let vals = metric_values(s);
    let metrics: BTreeMap<String, (f64, Option<(f64, f64)>)> = (0..METRICS.len())
        .into_par_iter()
        .map(|m| {
            let mut scratch = Vec::new();
            // percentile interval; for types and entropies it describes the
            // resampled statistic, which is biased low (resamples lose rare
            // types), so it can lie below the full-corpus value
            let ci = bootstrap_ci(n, b, seed.wrapping_add(m as u64), |c| {
                stat(it, settings, m, c, &mut scratch)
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
pub fn run(args: &CompareConfig) -> Result<()> {
    let settings = Settings {
        pipeline: args.pipeline.clone(),
        ..Settings::default()
    };
    let root = crate::bench::data_root(args.data.as_deref());
    let reg = Registry::load(&args.registry.clone().unwrap_or_else(default_path))?;
    let ids: Vec<String> = if args.against.is_empty() {
        reg.entries.iter().map(|e| e.id.clone()).collect()
    } else {
        args.against.clone()
    };
    let spec: CorpusSpec = args.spec.parse()?;
    let opts = args.read.clone();
    let (new_items, new_sum) = collect_items(&spec, &opts, &settings)?;
    let new_counts = new_items.type_counts();
    let new_total: u64 = new_counts.values().sum();
    let new_hist = new_sum.depth_hist.clone().unwrap_or_default();
    let mut out = vec![with_ci(
        &spec.name,
        &spec.name,
        &new_items,
        &new_sum,
        &settings,
        args.bootstrap as usize,
        args.seed,
    )];
    drop(new_items);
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
        // references are read as `report` reads them, so their figures are
        // the committed reports'; the read options are the new corpus's
        let (mut c, hist, vocab): (Compared, BTreeMap<u32, u64>, FxHashSet<u128>) =
            if e.missing(&root).is_none() {
                let (it, s) =
                    collect_items(&e.resolve(&root)?, &ReadOptions::default(), &settings)?;
                let c = with_ci(
                    &e.id,
                    &e.label,
                    &it,
                    &s,
                    &settings,
                    args.bootstrap as usize,
                    args.seed,
                );
                let hist = s.depth_hist.clone().unwrap_or_default();
                (c, hist, it.type_keys())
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
                let vocab = p.vocabulary.iter().map(|w| lower_key(w)).collect();
                (c, p.depth_hist.clone(), vocab)
            };
        c.depth_test = Some(mann_whitney(&new_hist, &hist));
        let unseen: u64 = new_counts
            .iter()
            .filter(|(k, _)| !vocab.contains(*k))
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
