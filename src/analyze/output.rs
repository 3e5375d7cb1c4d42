//! Rendering analysis results: the aligned terminal table and
//! `metrics.{csv,json,md}`, each written atomically through [`crate::io`].

use std::path::Path;

use comfy_table::{presets, CellAlignment, Table};

use crate::analyze::CorpusResult;
use crate::error::Result;
use crate::io::{write_atomic, CsvText};
use crate::metrics::Summary;

/// The aligned table printed on the terminal.
pub fn table(results: &[CorpusResult]) -> String {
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

/// `metrics.csv`: the fixed columns, full precision.
pub fn csv(results: &[CorpusResult]) -> String {
    let mut out = CsvText::new();
    out.row(Summary::COLUMNS);
    for r in results {
        let s = &r.summary;
        let u = |v: Option<u64>| v.map(|v| v.to_string()).unwrap_or_default();
        let f = |v: Option<f64>| v.map(|v| v.to_string()).unwrap_or_default();
        out.row([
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
        ]);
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
    let mut out = format!("| {} |\n", Summary::COLUMNS.join(" | "));
    out.push_str(&format!("|{}\n", "---|".repeat(Summary::COLUMNS.len())));
    for r in results {
        out.push_str(&format!(
            "| {} |\n",
            r.summary.row().join(" | ").replace("| |", "| – |")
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
