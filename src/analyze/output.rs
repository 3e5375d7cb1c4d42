//! Rendering analysis results: the aligned terminal table and
//! `metrics.{csv,json,md}`, each written atomically through [`crate::io`].

use std::path::Path;

use comfy_table::{presets, CellAlignment, Table};

use crate::analyze::CorpusResult;
use crate::error::Result;
use crate::io::{write_atomic, CsvText};
use crate::metrics::Summary;

/// The appended groups' column names of a run (every corpus of one run has
/// the same groups).
fn extended_names(results: &[CorpusResult]) -> Vec<&'static str> {
    results
        .first()
        .map(|r| r.summary.extended.names())
        .unwrap_or_default()
}

/// The aligned table printed on the terminal; the appended groups follow
/// as a second table, one row per column and one column per corpus.
pub fn table(results: &[CorpusResult]) -> String {
    let mut out = fixed_table(results);
    let names = extended_names(results);
    if !names.is_empty() {
        let mut t = Table::new();
        t.load_preset(presets::NOTHING);
        let mut header = vec!["metric".to_string()];
        header.extend(results.iter().map(|r| r.summary.corpus.clone()));
        t.set_header(header);
        for name in names {
            let mut row = vec![name.to_string()];
            row.extend(results.iter().map(|r| {
                r.summary
                    .extended
                    .get(name)
                    .map(|v| v.short())
                    .unwrap_or_default()
            }));
            t.add_row(row);
        }
        for i in 1..=results.len() {
            if let Some(c) = t.column_mut(i) {
                c.set_cell_alignment(CellAlignment::Right);
            }
        }
        out.push_str("\n\n");
        out.push_str(&t.to_string());
    }
    out
}

fn fixed_table(results: &[CorpusResult]) -> String {
    let mut t = Table::new();
    t.load_preset(presets::NOTHING);
    t.set_header(Summary::COLUMNS.to_vec());
    for r in results {
        t.add_row(r.summary.row());
    }
    for i in 1..Summary::COLUMNS.len() {
        if let Some(c) = t.column_mut(i) {
            c.set_cell_alignment(CellAlignment::Right);
        }
    }
    t.to_string()
}

/// `metrics.csv`: the fixed columns, then the appended groups' (empty
/// where undefined), full precision.
pub fn csv(results: &[CorpusResult]) -> String {
    let mut out = CsvText::new();
    let names = extended_names(results);
    out.row(Summary::COLUMNS.iter().chain(&names));
    for r in results {
        let s = &r.summary;
        let ext = names
            .iter()
            .map(|n| s.extended.get(n).map(|v| v.csv()).unwrap_or_default());
        let u = |v: Option<u64>| v.map(|v| v.to_string()).unwrap_or_default();
        let f = |v: Option<f64>| v.map(|v| v.to_string()).unwrap_or_default();
        out.row(
            [
                s.corpus.clone(),
                s.items.to_string(),
                u(s.sentences),
                u(s.words),
                u(s.syllables),
                f(s.kincaid),
                u(s.types),
                u(s.types_raw),
                f(s.words_per_sentence),
                f(s.depth_mean),
                f(s.depth_var),
                f(s.entropy_nn),
                f(s.entropy_vb),
                f(s.entropy_ad),
            ]
            .into_iter()
            .chain(ext),
        );
    }
    out.finish()
}

/// `metrics.json`: every field of every corpus.
pub fn json(results: &[CorpusResult]) -> String {
    let v = serde_json::json!({
        "tool": "corplex",
        "version": env!("CARGO_PKG_VERSION"),
        "corpora": results,
    });
    let mut s = serde_json::to_string_pretty(&v).expect("serializable");
    s.push('\n');
    s
}

/// `metrics.md`: a Markdown table.
pub fn markdown(results: &[CorpusResult]) -> String {
    let names = extended_names(results);
    let mut header: Vec<&str> = Summary::COLUMNS.to_vec();
    header.extend(&names);
    let mut out = format!("| {} |\n", header.join(" | "));
    out.push_str(&format!("|{}\n", "---|".repeat(header.len())));
    for r in results {
        let mut row = r.summary.row();
        row.extend(names.iter().map(|n| {
            r.summary
                .extended
                .get(n)
                .map(|v| v.short())
                .unwrap_or_default()
        }));
        out.push_str(&format!(
            "| {} |\n",
            row.join(" | ").replace("| |", "| – |")
        ));
    }
    out
}

/// Write the three files into `dir`.
pub fn write_all(dir: &Path, results: &[CorpusResult]) -> Result<()> {
    write_atomic(&dir.join("metrics.csv"), csv(results).as_bytes())?;
    write_atomic(&dir.join("metrics.json"), json(results).as_bytes())?;
    write_atomic(&dir.join("metrics.md"), markdown(results).as_bytes())?;
    Ok(())
}
