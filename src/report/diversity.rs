//! The report's "Dataset diversity" table and plot: the
//! [`diversity`](crate::metrics::diversity) group's package measures
//! (compression ratios, n-gram diversity, self-repetition, homogenization)
//! with distinct-2 and the near-duplicate share.

use std::path::Path;

use crate::error::Result;
use crate::io::{write_atomic, CsvText};
use crate::metrics::diversity::COLUMNS;
use crate::metrics::extended::Val;
use crate::metrics::Summary;
use crate::report::plots;
use crate::report::tables::Row;

/// The table's columns: (column, heading).
const SHOWN: [(&str, &str); 7] = [
    ("compression_ratio_gzip", "CR gzip"),
    ("compression_ratio_xz", "CR xz"),
    ("ngram_diversity_score", "NGD (1-4)"),
    ("self_repetition_score", "Self-rep."),
    ("homogenization_score_rougel", "Hom. ROUGE-L"),
    ("distinct_2", "Distinct-2"),
    ("near_duplicate_share", "Near-dup."),
];

fn value<'a>(row: &'a Row, col: &str) -> Option<&'a Val> {
    row.summary.extended.get(col)
}

fn cell(s: &Summary, col: &str) -> String {
    match s.extended.get(col).and_then(Val::as_f64) {
        Some(v) => format!("{v:.3}"),
        None => "–".into(),
    }
}

/// Whether any row carries the diversity columns.
pub fn present(rows: &[Row]) -> bool {
    rows.iter()
        .any(|r| value(r, "compression_ratio_gzip").is_some())
}

/// The Markdown section (empty without diversity columns).
pub fn markdown(rows: &[Row]) -> String {
    if !present(rows) {
        return String::new();
    }
    let mut out = format!(
        "\n## Dataset diversity\n\ndiversity 0.3.1 on the items: compression ratios (gzip, xz), n-gram diversity (n = 1..4), self-repetition (4-grams), homogenization (mean ROUGE-L F1 over pairs; seeded sample of 500 items above 500); distinct-2 (lowercased words within items); share of items with a near-duplicate (Jaccard ≥ 0.8 over word 5-grams, MinHash LSH candidates).\n\n| Dataset | {} |\n|---|{}\n",
        SHOWN.map(|(_, h)| h).join(" | "),
        "---:|".repeat(SHOWN.len())
    );
    for r in rows {
        let cells: Vec<String> = SHOWN.iter().map(|(c, _)| cell(&r.summary, c)).collect();
        out.push_str(&format!("| {} | {} |\n", r.label, cells.join(" | ")));
    }
    out
}

/// The LaTeX cells of one corpus (for [`super::tables::latex`]).
pub fn latex_cells(s: &Summary) -> String {
    SHOWN
        .iter()
        .map(|(c, _)| cell(s, c))
        .collect::<Vec<_>>()
        .join(" & ")
}

/// The LaTeX header of the table.
pub const LATEX_HEADER: &str =
    "Dataset & CR gzip & CR xz & NGD & Self-rep. & Hom. & Dist-2 & Near-dup.";

/// `dataset_diversity.csv`: the group's columns at full precision (empty
/// where undefined).
pub fn csv(rows: &[Row]) -> String {
    let mut out = CsvText::new();
    out.row(
        ["id", "label", "group"]
            .into_iter()
            .chain(COLUMNS.iter().copied()),
    );
    for r in rows {
        let mut line = vec![r.id.clone(), r.label.clone(), r.group.clone()];
        line.extend(
            COLUMNS
                .iter()
                .map(|c| value(r, c).map(Val::csv).unwrap_or_default()),
        );
        out.row(line);
    }
    out.finish()
}

/// Write `dataset_diversity.csv` and `dataset_diversity.png` (gzip
/// compression ratio per corpus) into `out`, when the rows
/// carry the diversity columns.
pub fn write(out: &Path, rows: &[Row]) -> Result<()> {
    if !present(rows) {
        return Ok(());
    }
    write_atomic(&out.join("dataset_diversity.csv"), csv(rows).as_bytes())?;
    let labels: Vec<String> = rows.iter().map(|r| r.label.clone()).collect();
    let values: Vec<f64> = rows
        .iter()
        .map(|r| {
            value(r, "compression_ratio_gzip")
                .and_then(Val::as_f64)
                .unwrap_or(0.0)
        })
        .collect();
    plots::bars(
        &out.join("dataset_diversity.png"),
        "Compression ratio, gzip (diversity 0.3.1; higher = more repetitive)",
        "original / compressed bytes",
        &labels,
        &values,
        None,
        false,
    )
}
