//! `corplex compare`: a new dataset beside the reference corpora, with what
//! the usual tools do not give — 95% bootstrap intervals (items resampled,
//! seeded) where resampling items estimates something meaningful, type
//! counts compared at equal size, a Mann–Whitney U test of the depth
//! distributions with its effect size, and the share of the new corpus's
//! tokens unseen in each reference. A reference whose raw data is absent is
//! read from its profile (point values, no interval).
//!
//! Intervals: Flesch–Kincaid, depth mean and variance and the three
//! entropies get a bias-corrected percentile interval
//! ([`bc_interval`]), which contains its estimate; where the estimate
//! still falls outside (every resample on one side) the value is printed
//! bare. The type count `types` is size-dependent and resampling can only
//! lose types, so it is a plain count with no interval; `types_at_n` is
//! the comparable figure: the expected number of (lowercased) word types
//! in N random word tokens — the tokens `types` counts, punctuation
//! excluded — by exact rarefaction ([`types_at_n`]), with the same N for
//! every corpus (`--types-at`, default 1,000, lowered to the smallest
//! corpus's word tokens). A profile holds no type frequencies, so a
//! profile reference has no `types_at_n`.
//!
//! The appended groups computed here (`readability_all`, `lexdiv`,
//! `diversity`) follow the fixed metrics, their point values `analyze`'s;
//! the columns resampling items estimates (readability_all's ten formulas
//! of additive counts, `msttr`, `mattr`, `mtld`, `hdd`,
//! `homogenization_score_rougel`) get a bias-corrected interval, each
//! resample recomputed by the group's own code on the resampled items in
//! corpus order ([`Appended`]); the others are point values, and
//! lexdiv's `types_at_n` gives way to the `types_at_n` above (same N for
//! every corpus).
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
use crate::metrics::items::{Appended, ItemTable};
use crate::metrics::types::{lower_key, types_at_n};
use crate::metrics::Summary;
use crate::report::profile::Profile;
use crate::report::registry::{default_path, Registry};
use crate::report::stats::{bc_interval, bootstrap_replicates, mann_whitney, MannWhitney};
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
    /// Sample size of `types_at_n` in word tokens (at least 1; lowered to
    /// the smallest corpus's word tokens).
    pub types_at: u64,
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
) -> Result<(ItemTable, Summary, Appended)> {
    let (r, table) = analyze_spec_items(spec, opts, settings, true)?;
    if r.skipped > 0 {
        eprintln!(
            "corplex: {}: skipped {} malformed record(s); first at {}",
            spec.name,
            r.skipped,
            r.skipped_at.first().map(String::as_str).unwrap_or("?")
        );
    }
    let appended = Appended::new(&r.accumulator, &table, settings.groups, &settings.extended);
    Ok((table, r.summary, appended))
}

const METRICS: [&str; 8] = [
    "kincaid",
    "depth_mean",
    "depth_var",
    "types",
    "types_at_n",
    "entropy_nn",
    "entropy_vb",
    "entropy_ad",
];

/// Index in [`METRICS`] of `types_at_n`, filled in once every corpus is read.
const TYPES_AT_N: usize = 4;

/// Whether metric `metric` of [`METRICS`] gets a bootstrap interval (all
/// but the type counts).
fn bootstrapped(metric: usize) -> bool {
    !matches!(metric, 3 | TYPES_AT_N)
}

/// Bootstrapped metric `metric` of [`METRICS`] on the multiset of items
/// `w`, by the accumulators' formulas (NaN for the others).
fn stat(it: &ItemTable, st: &Settings, metric: usize, w: &[u32], scratch: &mut Vec<u64>) -> f64 {
    match metric {
        0 => it.kincaid(w),
        1 => it.depth_mean_var(w).0,
        2 => it.depth_mean_var(w).1,
        5..=7 => it.entropy(metric - 5, w, st.entropy_base, st.entropy_norm, scratch),
        _ => f64::NAN,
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
    /// Metric → (value, 95% interval; none where the metric has none,
    /// see the module notes). A value absent from a profile is `null`.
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

fn metric_values(s: &Summary) -> [Option<f64>; 8] {
    [
        s.kincaid,
        s.depth_mean,
        s.depth_var,
        s.types.map(|t| t as f64),
        // filled in later from the type frequencies
        None,
        s.entropy_nn,
        s.entropy_vb,
        s.entropy_ad,
    ]
}

/// A value and its 95% interval (none where the metric has none).
type WithCi = (f64, Option<(f64, f64)>);

/// The appended groups' columns of `s` (all but those named like one of
/// [`METRICS`]), with a bias-corrected interval for the bootstrapped ones
/// ([`Appended::bootstrapped`]) from `b` resamples of its `n` items.
fn appended_with_ci(
    s: &Summary,
    ap: &Appended,
    n: usize,
    b: usize,
    seed: u64,
) -> Vec<(String, WithCi)> {
    let mut reps: Vec<Vec<crate::metrics::extended::Column>> = Vec::new();
    if !ap.is_empty() {
        // one seed for the appended groups, after the fixed metrics' seeds
        bootstrap_replicates(n, b, seed.wrapping_add(METRICS.len() as u64), |w| {
            reps.push(ap.resampled(w));
            0.0
        });
    }
    s.extended
        .columns
        .iter()
        .filter(|c| !METRICS.contains(&c.name))
        .map(|c| {
            let v = c.value.as_f64().unwrap_or(f64::NAN);
            let ci = Appended::bootstrapped(c.name)
                .then(|| {
                    let r: Vec<f64> = reps
                        .iter()
                        .filter_map(|cols| cols.iter().find(|x| x.name == c.name))
                        .map(|x| x.value.as_f64().unwrap_or(f64::NAN))
                        .collect();
                    bc_interval(v, &r, 0.95)
                })
                .flatten();
            (c.name.to_string(), (v, ci))
        })
        .collect()
}

#[allow(clippy::too_many_arguments)]
fn with_ci(
    id: &str,
    label: &str,
    it: &ItemTable,
    s: &Summary,
    ap: &Appended,
    settings: &Settings,
    b: usize,
    seed: u64,
) -> Compared {
    let n = it.len();
    let vals = metric_values(s);
    let mut metrics: BTreeMap<String, (f64, Option<(f64, f64)>)> = (0..METRICS.len())
        .into_par_iter()
        .map(|m| {
            let mut scratch = Vec::new();
            let v = vals[m].unwrap_or(f64::NAN);
            // a bias-corrected interval, dropped if it would exclude v
            let ci = bootstrapped(m)
                .then(|| {
                    let reps = bootstrap_replicates(n, b, seed.wrapping_add(m as u64), |c| {
                        stat(it, settings, m, c, &mut scratch)
                    });
                    bc_interval(v, &reps, 0.95)
                })
                .flatten();
            (METRICS[m].to_string(), (v, ci))
        })
        .collect();
    metrics.extend(appended_with_ci(s, ap, n, b, seed));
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
    let d = match metric {
        "types" => 0,
        "types_at_n" => 1,
        m if METRICS.contains(&m) => 2,
        // the appended groups' ratios
        _ => 3,
    };
    if v.is_nan() {
        return "–".into();
    }
    match ci {
        Some((lo, hi)) => format!("{v:.d$} [{lo:.d$}, {hi:.d$}]"),
        None => format!("{v:.d$}"),
    }
}

/// Run `corplex compare`.
pub fn run(args: &CompareConfig) -> Result<()> {
    let settings = Settings {
        pipeline: args.pipeline.clone(),
        groups: crate::metrics::Groups {
            readability_all: true,
            lexdiv: true,
            diversity: true,
            ..Default::default()
        },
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
    let (new_items, new_sum, new_ap) = collect_items(&spec, &opts, &settings)?;
    let new_counts = new_items.type_counts();
    let new_total: u64 = new_counts.values().sum();
    // word-token counts per type of each raw corpus (for `types_at_n`),
    // in the order of `out`
    let mut freqs: Vec<Option<Vec<u64>>> = vec![Some(new_counts.values().copied().collect())];
    let new_hist = new_sum.depth_hist.clone().unwrap_or_default();
    let mut out = vec![with_ci(
        &spec.name,
        &spec.name,
        &new_items,
        &new_sum,
        &new_ap,
        &settings,
        args.bootstrap as usize,
        args.seed,
    )];
    drop((new_items, new_ap));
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
                let (it, s, ap) =
                    collect_items(&e.resolve(&root)?, &ReadOptions::default(), &settings)?;
                let c = with_ci(
                    &e.id,
                    &e.label,
                    &it,
                    &s,
                    &ap,
                    &settings,
                    args.bootstrap as usize,
                    args.seed,
                );
                let hist = s.depth_hist.clone().unwrap_or_default();
                freqs.push(Some(it.type_counts().into_values().collect()));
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
                freqs.push(None);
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
    // types at equal size: the same N for every corpus with type frequencies
    let types_n = freqs
        .iter()
        .flatten()
        .map(|f| f.iter().sum::<u64>())
        .fold(args.types_at.max(1), u64::min);
    for (c, f) in out.iter_mut().zip(&freqs) {
        let v = f.as_ref().map_or(f64::NAN, |f| {
            let mut f = f.clone();
            // the sum's order fixed, so the value is the same on every run
            f.sort_unstable();
            types_at_n(f, types_n)
        });
        c.metrics.insert(METRICS[TYPES_AT_N].to_string(), (v, None));
    }
    // the fixed metrics, then the appended groups' columns (a profile
    // reference has none: `–`)
    let mut names: Vec<&str> = METRICS.to_vec();
    if let Some(s) = out.first().and_then(|c| c.summary.as_ref()) {
        names.extend(
            s.extended
                .names()
                .into_iter()
                .filter(|n| !METRICS.contains(n)),
        );
    }
    let value = |c: &Compared, m: &str| c.metrics.get(m).copied().unwrap_or((f64::NAN, None));
    // terminal table
    let mut t = comfy_table::Table::new();
    t.load_preset(comfy_table::presets::NOTHING);
    let mut header = vec!["metric".to_string()];
    header.extend(out.iter().map(|c| c.label.clone()));
    t.set_header(header);
    for &m in &names {
        let mut row = vec![if m == "types_at_n" {
            format!("types_at_n (N = {types_n})")
        } else {
            m.to_string()
        }];
        row.extend(out.iter().map(|c| {
            let (v, ci) = value(c, m);
            fmt_cell(m, v, ci)
        }));
        t.add_row(row);
    }
    let mut row = vec!["depth vs new: MWU p (r)".to_string(), "–".to_string()];
    row.extend(out.iter().skip(1).map(|c| {
        c.depth_test
            .map(|d| format!("{} ({:+.2})", d.p_text(), d.effect_r))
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
            for &m in &names {
                let (v, ci) = value(c, m);
                let v = if v.is_nan() {
                    String::new()
                } else {
                    v.to_string()
                };
                let (lo, hi) = ci
                    .map(|(a, b)| (a.to_string(), b.to_string()))
                    .unwrap_or_default();
                csv.push_str(&format!("{},{},{m},{v},{lo},{hi}\n", c.id, c.source));
            }
        }
        write_atomic(&dir.join("compare.csv"), csv.as_bytes())?;
        let json = serde_json::json!({"new": spec.name, "bootstrap": args.bootstrap, "seed": args.seed, "types_at_n_tokens": types_n, "corpora": out});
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
