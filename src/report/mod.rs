//! Reports: the study's complexity tables and plots regenerated from the
//! registered corpora, corpus profiles, and the comparison of a new dataset
//! against the references.
//!
//! Stages: [`registry`] (which corpora, where) → analysis (the `analyze`
//! pipeline, corpora in parallel) → [`profile`] (recomputable summaries) →
//! [`tables`] (CSV, Markdown, LaTeX) and [`plots`] (PNG) → [`compare`].

pub mod compare;
pub mod diversity;
pub mod lexdiv;
pub mod plots;
pub mod profile;
pub mod registry;
pub mod shards;
pub mod stats;
pub mod tables;

use std::path::{Path, PathBuf};

use indicatif::ProgressBar;
use serde::Serialize;

use crate::analyze::{analyze_spec, Settings};
use crate::corpus::ReadOptions;
use crate::error::Result;
use crate::io::write_atomic;
use crate::metrics::extended::ExtOptions;
use crate::metrics::{Groups, Summary};
use profile::Profile;
use registry::{Entry, Registry};
use tables::{Missing, Row};

/// Where `corplex report` reads and writes, and with which tagger.
#[derive(Debug, Clone)]
pub struct ReportConfig {
    /// Data root (else $CORPLEX_DATA, else corpora/data).
    pub data: Option<PathBuf>,
    /// Output folder.
    pub out: PathBuf,
    /// Registry file.
    pub registry: Option<PathBuf>,
    /// POS tagger: `perceptron` (built in) or `bert:DIR`.
    pub tagger: String,
    /// Syntax pipeline (`--syntax`).
    pub syntax: crate::syntax::accurate::SyntaxMode,
    /// The accurate model's folder (`--syntax-model`).
    pub syntax_model: Option<PathBuf>,
    /// No progress bar.
    pub quiet: bool,
}

/// The registry entries that were read, with their results.
pub type Analyzed = Vec<(Entry, crate::analyze::CorpusResult)>;

/// Analyse the present registry entries in parallel; list the absent ones.
pub fn analyze_registry(
    reg: &Registry,
    root: &Path,
    only: Option<&[String]>,
    pipeline: &crate::syntax::PipelineChoice,
    quiet: bool,
) -> Result<(Analyzed, Vec<Missing>)> {
    let chosen: Vec<&Entry> = reg
        .entries
        .iter()
        .filter(|e| only.is_none_or(|ids| ids.iter().any(|i| i == &e.id)))
        .collect();
    let mut missing = Vec::new();
    let mut present = Vec::new();
    for e in chosen {
        match e.missing(root) {
            Some(reason) => missing.push(Missing {
                id: e.id.clone(),
                label: e.label.clone(),
                reason,
            }),
            None => present.push(e.clone()),
        }
    }
    let pb = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(present.len() as u64)
    };
    pb.set_message("corpora");
    // profiles carry the vocabulary (compare's unseen-token share)
    let settings = Settings {
        groups: Groups {
            lexdiv: true,
            diversity: true,
            ..Groups::default()
        },
        vocabulary: true,
        pipeline: pipeline.clone(),
        ..Settings::default()
    };
    let opts = ReadOptions::default();
    // One OS thread per corpus feeds the shared pool (analyze_spec blocks on
    // its chunk results, so it must not run on a pool thread itself).
    let results: Vec<Result<(Entry, crate::analyze::CorpusResult)>> = std::thread::scope(|scope| {
        let handles: Vec<_> = present
            .iter()
            .map(|e| {
                let (pb, settings, opts) = (&pb, &settings, &opts);
                scope.spawn(move || {
                    let spec = e.resolve(root)?;
                    let r = analyze_spec(&spec, opts, settings, true)?;
                    pb.inc(1);
                    Ok((e.clone(), r))
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join().unwrap_or_else(|_| {
                    Err(crate::error::Error::Other(
                        "a corpus worker panicked".into(),
                    ))
                })
            })
            .collect()
    });
    pb.finish_and_clear();
    let results = results.into_iter().collect::<Result<Vec<_>>>()?;
    Ok((results, missing))
}

#[derive(Serialize)]
struct ReportJson<'a> {
    tool: &'static str,
    version: &'static str,
    data_root: String,
    corpora: Vec<RowJson<'a>>,
    missing: &'a [Missing],
}

#[derive(Serialize)]
struct RowJson<'a> {
    id: &'a str,
    label: &'a str,
    group: &'a str,
    #[serde(flatten)]
    summary: &'a Summary,
}

/// Write the tables, metrics.json and the plots of `rows` into `out`.
/// `lexdiv_n` is the sample size of the rows' `types_at_n` ([`lexdiv`]).
pub fn write_report(
    out: &Path,
    rows: &[Row],
    missing: &[Missing],
    data_root: &str,
    lexdiv_n: u64,
) -> Result<()> {
    write_atomic(
        &out.join("complexity.csv"),
        tables::complexity_csv(rows).as_bytes(),
    )?;
    write_atomic(
        &out.join("pos_entropy.csv"),
        tables::entropy_csv(rows).as_bytes(),
    )?;
    write_atomic(
        &out.join("tables.md"),
        tables::markdown(rows, missing, lexdiv_n).as_bytes(),
    )?;
    write_atomic(
        &out.join("tables.tex"),
        tables::latex(rows, missing, lexdiv_n).as_bytes(),
    )?;
    let json = ReportJson {
        tool: "corplex",
        version: env!("CARGO_PKG_VERSION"),
        data_root: data_root.to_string(),
        corpora: rows
            .iter()
            .map(|r| RowJson {
                id: &r.id,
                label: &r.label,
                group: &r.group,
                summary: &r.summary,
            })
            .collect(),
        missing,
    };
    write_atomic(
        &out.join("metrics.json"),
        (serde_json::to_string_pretty(&json).expect("serializable") + "\n").as_bytes(),
    )?;
    lexdiv::write(out, rows, lexdiv_n)?;
    diversity::write(out, rows)?;
    write_plots(out, rows)
}

/// The five PNG plots.
pub fn write_plots(out: &Path, rows: &[Row]) -> Result<()> {
    let labels: Vec<String> = rows.iter().map(|r| r.label.clone()).collect();
    let get = |f: fn(&Summary) -> Option<f64>| {
        rows.iter()
            .map(|r| f(&r.summary).unwrap_or(0.0))
            .collect::<Vec<f64>>()
    };
    std::fs::create_dir_all(out).map_err(|e| crate::error::Error::io(out, e))?;
    plots::bars(
        &out.join("kincaid.png"),
        "Flesch–Kincaid grade",
        "grade",
        &labels,
        &get(|s| s.kincaid),
        None,
        false,
    )?;
    let sd: Vec<f64> = get(|s| s.depth_var).iter().map(|v| v.sqrt()).collect();
    plots::bars(
        &out.join("depth.png"),
        "Dependency tree depth (mean ± sd)",
        "nodes on the longest path",
        &labels,
        &get(|s| s.depth_mean),
        Some(&sd),
        false,
    )?;
    let hists: Vec<_> = rows
        .iter()
        .map(|r| r.summary.depth_hist.clone().unwrap_or_default())
        .collect();
    plots::depth_boxes(
        &out.join("depth_distribution.png"),
        "Tree depth per sentence (box: quartiles; whiskers: data within 1.5 IQR)",
        &labels,
        &hists,
    )?;
    plots::bars(
        &out.join("types.png"),
        "Number of word types (log scale)",
        "#types",
        &labels,
        &get(|s| s.types.map(|t| t as f64)),
        None,
        true,
    )?;
    plots::grouped_bars(
        &out.join("pos_entropy.png"),
        "Entropy of word use per POS family",
        "entropy (bits)",
        &labels,
        &[
            ("NN", get(|s| s.entropy_nn)),
            ("VB", get(|s| s.entropy_vb)),
            ("AD", get(|s| s.entropy_ad)),
        ],
    )
}

/// Run `corplex report`.
pub fn run(args: &ReportConfig) -> Result<()> {
    let pipeline =
        crate::syntax::accurate::choose(&args.tagger, args.syntax, args.syntax_model.as_deref())?;
    let root = crate::bench::data_root(args.data.as_deref());
    let reg = Registry::load(&args.registry.clone().unwrap_or_else(registry::default_path))?;
    let (results, missing) = analyze_registry(&reg, &root, None, &pipeline, args.quiet)?;
    for m in &missing {
        eprintln!(
            "corplex: {} ({}) is registered but absent: {}",
            m.label, m.id, m.reason
        );
    }
    if results.is_empty() {
        return Err(crate::error::Error::Usage(format!(
            "none of the {} registered corpora is present under the data root {} (set --data or CORPLEX_DATA)",
            missing.len(),
            root.display()
        )));
    }
    let mut rows = Vec::new();
    let profiles_dir = args.out.join("profiles");
    for (e, r) in &results {
        let p = Profile::from_accumulator(
            &r.accumulator,
            &e.id,
            &e.label,
            &e.group,
            &e.spec,
            Settings::default().tree_style,
        );
        write_atomic(
            &profiles_dir.join(format!("{}.json", e.id)),
            p.to_json().as_bytes(),
        )?;
        rows.push(Row {
            id: e.id.clone(),
            label: e.label.clone(),
            group: e.group.clone(),
            summary: r.summary.clone(),
        });
    }
    // types_at_n at one size for every corpus
    let states = || results.iter().map(|(_, r)| &r.accumulator.lexdiv);
    let lexdiv_n = lexdiv::common_size(states(), ExtOptions::default().types_at);
    lexdiv::set_types_at(&mut rows, states(), lexdiv_n);
    write_report(
        &args.out,
        &rows,
        &missing,
        &root.display().to_string(),
        lexdiv_n,
    )?;
    println!("{}", tables::markdown(&rows, &missing, lexdiv_n));
    eprintln!(
        "corplex: wrote {} corpora to {}",
        rows.len(),
        args.out.display()
    );
    Ok(())
}
