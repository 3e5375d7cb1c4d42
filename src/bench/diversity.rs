//! `corplex bench --peer diversity`: the `diversity` group against the
//! `diversity` package 0.3.1 (`benches/diversity_peer.py`), timed in the
//! same run on the same items, best of `--repeat` each.
//!
//! Per measure: corplex's function on the items as `analyze` read them
//! against the package's function on the items the peers' reader gives
//! (reading untimed on both sides). The group row times corplex's whole
//! `analyze --metrics diversity` path (reading, tokenizing, every column
//! but homogenization, distinct-n and near-duplicates included) against
//! the sum of the package's four measures. Homogenization, quadratic and
//! in pure Python in rouge_score, is timed apart on the first
//! [`HOMOGENIZATION_ITEMS`] items (the package once).

use std::path::Path;
use std::time::Instant;

use serde::Serialize;

use super::BenchConfig;
use crate::analyze::{analyze_spec, Settings};
use crate::corpus::{CorpusSpec, ReadOptions};
use crate::error::{Error, Result};
use crate::metrics::diversity::{self as div, compression, homogenization, minhash, ngrams};
use crate::metrics::extended::{ExtOptions, Val};

/// Items of the homogenization timing (the corpus's first ones).
pub const HOMOGENIZATION_ITEMS: usize = 50;

/// One measure's timings on one corpus.
#[derive(Debug, Clone, Serialize)]
pub struct DiversityRow {
    /// Corpus name.
    pub corpus: String,
    /// The measure (a column, `group` or `homogenization_first_N`).
    pub measure: String,
    /// Items it ran on.
    pub items: usize,
    /// corplex seconds (best run).
    pub corplex_s: f64,
    /// The package's seconds (best run), when the peer ran and has it.
    pub peer_s: Option<f64>,
    /// Peer seconds ÷ corplex seconds.
    pub ratio: Option<f64>,
    /// corplex's value.
    pub corplex_value: Option<f64>,
    /// The package's value.
    pub peer_value: Option<f64>,
}

/// Best wall time of `f` over `repeat` runs, with its last value.
fn best<T>(repeat: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut t = f64::INFINITY;
    let mut v = None;
    for _ in 0..repeat.max(1) {
        let s = Instant::now();
        v = Some(f());
        t = t.min(s.elapsed().as_secs_f64());
    }
    (t, v.expect("at least one run"))
}

fn peer(py: &Path, args: &BenchConfig, spec: &str) -> Result<serde_json::Value> {
    let items = HOMOGENIZATION_ITEMS.to_string();
    super::peer_script(
        py,
        "benches/diversity_peer.py",
        &["--homogenization-items", &items],
        &args.peers,
        args.repeat,
        spec,
    )
}

/// The rows of one corpus.
fn corpus_rows(args: &BenchConfig, s: &str) -> Result<Vec<DiversityRow>> {
    let spec: CorpusSpec = s.parse()?;
    let repeat = args.repeat.max(1);
    // the group end to end, homogenization off (--pairs-max 0)
    let settings = Settings {
        groups: "diversity".parse()?,
        extended: ExtOptions {
            pairs_max: 0,
            ..ExtOptions::default()
        },
        ..Default::default()
    };
    let (group_s, r) = best(repeat, || {
        analyze_spec(&spec, &ReadOptions::default(), &settings, true)
    });
    let r = r?;
    let items = r.accumulator.diversity.items();
    let n = items.len();
    let seed = ExtOptions::default().seed;
    let f = |v: Val| v.as_f64();
    let mut ours: Vec<(&str, f64, Option<f64>)> = vec![
        {
            let (t, v) = best(repeat, || compression::gzip_ratio(&items));
            ("compression_ratio_gzip", t, f(div::round3(v)))
        },
        {
            let (t, v) = best(repeat, || compression::xz_ratio(&items));
            ("compression_ratio_xz", t, f(div::round3(v)))
        },
        {
            let (t, v) = best(repeat, || ngrams::ngram_diversity(&items, 4));
            ("ngram_diversity_score", t, f(div::round3(v)))
        },
        {
            let (t, v) = best(repeat, || ngrams::self_repetition(&items, 4));
            ("self_repetition_score", t, f(v))
        },
        {
            let (t, v) = best(repeat, || ngrams::distinct_n(&items, 4));
            ("distinct_1..4", t, f(v[1].clone()))
        },
        {
            let p = minhash::Params::new(seed);
            let (t, v) = best(repeat, || minhash::near_duplicate_share(&items, &p));
            ("near_duplicate_share", t, f(v))
        },
    ];
    let h = n.min(HOMOGENIZATION_ITEMS);
    let (homog_s, homog) = best(repeat, || {
        homogenization::homogenization(&items[..h], h, seed)
    });
    let homog = homog.ok().map(|x| x.score);
    let p = match &args.python {
        Some(py) => Some(peer(py, args, s)?),
        None => None,
    };
    if let Some(p) = &p {
        if p["items"].as_u64() != Some(n as u64) {
            return Err(Error::Other(format!(
                "{}: the peer read {} items, corplex {n}",
                spec.name, p["items"]
            )));
        }
    }
    let peer_of = |m: &str| -> (Option<f64>, Option<f64>) {
        let Some(p) = &p else { return (None, None) };
        let x = &p["measures"][m];
        (x["seconds"].as_f64(), x["value"].as_f64())
    };
    let row = |measure: String,
               items: usize,
               ours: (f64, Option<f64>),
               peer: (Option<f64>, Option<f64>)| DiversityRow {
        corpus: spec.name.clone(),
        measure,
        items,
        corplex_s: ours.0,
        peer_s: peer.0,
        ratio: peer.0.map(|t| t / ours.0),
        corplex_value: ours.1,
        peer_value: peer.1,
    };
    let mut rows: Vec<DiversityRow> = ours
        .drain(..)
        .map(|(m, t, v)| row(m.to_string(), n, (t, v), peer_of(m)))
        .collect();
    let package_total: Option<f64> = p.as_ref().map(|_| {
        [
            "compression_ratio_gzip",
            "compression_ratio_xz",
            "ngram_diversity_score",
            "self_repetition_score",
        ]
        .iter()
        .filter_map(|m| peer_of(m).0)
        .sum()
    });
    rows.push(row(
        "group (analyze, no homogenization)".into(),
        n,
        (group_s, None),
        (package_total, None),
    ));
    let ph = p.as_ref().map(|p| &p["homogenization"]);
    rows.push(row(
        format!("homogenization_first_{h}"),
        h,
        (
            homog_s,
            homog.map(|v| div::round3(Val::Float(v)).as_f64().unwrap_or(v)),
        ),
        (
            ph.and_then(|x| x["seconds"].as_f64()),
            ph.and_then(|x| x["value"].as_f64()),
        ),
    ));
    // corplex alone: the 500-item seeded sample `analyze` uses
    let m = ExtOptions::default().pairs_max;
    let (t, v) = best(1, || homogenization::homogenization(&items, m, seed));
    rows.push(row(
        format!("homogenization_sample_{}", n.min(m)),
        n.min(m),
        (t, v.ok().map(|x| x.score)),
        (None, None),
    ));
    Ok(rows)
}

/// Run `--peer diversity` on `specs` and print the table.
pub fn run(args: &BenchConfig, specs: &[String]) -> Result<()> {
    let mut rows = Vec::new();
    for s in specs {
        rows.extend(corpus_rows(args, s)?);
    }
    println!("threads: {}", rayon::current_num_threads());
    println!(
        "{:<14} {:<36} {:>6} {:>10} {:>10} {:>9} {:>10} {:>10}",
        "corpus", "measure", "items", "corplex_s", "peer_s", "ratio", "ours", "peer"
    );
    let o = |v: Option<f64>, d: usize| v.map(|v| format!("{v:.d$}")).unwrap_or("-".into());
    for r in &rows {
        println!(
            "{:<14} {:<36} {:>6} {:>10.4} {:>10} {:>9} {:>10} {:>10}",
            r.corpus,
            r.measure,
            r.items,
            r.corplex_s,
            o(r.peer_s, 4),
            r.ratio.map(super::ratio_text).unwrap_or("-".into()),
            o(r.corplex_value, 4),
            o(r.peer_value, 4),
        );
    }
    if let Some(out) = &args.out {
        let s = serde_json::to_string_pretty(&rows).expect("serializable") + "\n";
        crate::io::write_atomic(out, s.as_bytes())?;
    }
    Ok(())
}
