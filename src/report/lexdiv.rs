//! The report's "Lexical diversity" table and plot: `types_at_n`, `mtld`,
//! `hdd` and `mattr` of the [`lexdiv`](crate::metrics::lexdiv) group.
//!
//! `types_at_n` is compared at one sample size N for every corpus: the
//! default 1,000 tokens, lowered to the smallest corpus's token count
//! (lexicalrichness tokens) so that no corpus is left without a value; the
//! report recomputes it at that N from each corpus's tokens.

use std::path::Path;

use crate::error::Result;
use crate::io::{write_atomic, CsvText};
use crate::metrics::extended::{Column, Val};
use crate::metrics::lexdiv::State;
use crate::metrics::Summary;
use crate::report::plots;
use crate::report::tables::Row;

/// The table's columns: (column, heading).
const SHOWN: [(&str, &str); 4] = [
    ("types_at_n", "Types in N tokens"),
    ("mtld", "MTLD"),
    ("hdd", "HD-D"),
    ("mattr", "MATTR"),
];

/// The common sample size: `n`, lowered to the smallest token count of
/// `states` (at least 1).
pub fn common_size<'a>(states: impl IntoIterator<Item = &'a State>, n: u64) -> u64 {
    states
        .into_iter()
        .map(|s| s.tokens() as u64)
        .fold(n, u64::min)
        .max(1)
}

/// Replace each row's `types_at_n` by its value at `n` tokens, from the
/// row's lexdiv state (rows and states in the same order).
pub fn set_types_at<'a>(rows: &mut [Row], states: impl IntoIterator<Item = &'a State>, n: u64) {
    for (row, st) in rows.iter_mut().zip(states) {
        let fresh = st.types_at(n);
        if let Some(c) = row
            .summary
            .extended
            .columns
            .iter_mut()
            .find(|c| c.name == "types_at_n")
        {
            *c = Column::new("types_at_n", fresh);
        }
    }
}

fn value<'a>(row: &'a Row, col: &str) -> Option<&'a Val> {
    row.summary.extended.get(col)
}

fn cell(s: &Summary, col: &str, d: usize) -> String {
    match s.extended.get(col).and_then(Val::as_f64) {
        Some(v) => format!("{v:.d$}"),
        None => "–".into(),
    }
}

fn digits(col: &str) -> usize {
    match col {
        "types_at_n" | "mtld" => 1,
        _ => 3,
    }
}

/// Whether any row carries the lexdiv columns.
pub fn present(rows: &[Row]) -> bool {
    rows.iter().any(|r| value(r, "mtld").is_some())
}

/// The Markdown section (empty without lexdiv columns).
pub fn markdown(rows: &[Row], n: u64) -> String {
    if !present(rows) {
        return String::new();
    }
    let mut out = format!(
        "\n## Lexical diversity\n\nlexicalrichness tokens; types in N = {n} tokens by rarefaction; MTLD (0.72), HD-D (42 draws), MATTR (window 100).\n\n| Dataset | {} |\n|---|---:|---:|---:|---:|\n",
        SHOWN.map(|(_, h)| h).join(" | ")
    );
    for r in rows {
        let cells: Vec<String> = SHOWN
            .iter()
            .map(|(c, _)| cell(&r.summary, c, digits(c)))
            .collect();
        out.push_str(&format!("| {} | {} |\n", r.label, cells.join(" | ")));
    }
    out
}

/// The LaTeX cells of one corpus (for [`super::tables::latex`]).
pub fn latex_cells(s: &Summary) -> String {
    SHOWN
        .iter()
        .map(|(c, _)| cell(s, c, digits(c)))
        .collect::<Vec<_>>()
        .join(" & ")
}

/// `lexical_diversity.csv`: the four columns at full precision.
pub fn csv(rows: &[Row], n: u64) -> String {
    let mut out = CsvText::new();
    out.row([
        "id",
        "label",
        "group",
        "types_at_n_tokens",
        "types_at_n",
        "mtld",
        "hdd",
        "mattr",
    ]);
    for r in rows {
        let mut line = vec![
            r.id.clone(),
            r.label.clone(),
            r.group.clone(),
            n.to_string(),
        ];
        line.extend(
            SHOWN
                .iter()
                .map(|(c, _)| value(r, c).map(Val::csv).unwrap_or_default()),
        );
        out.row(line);
    }
    out.finish()
}

/// Write `lexical_diversity.csv` and `lexical_diversity.png` (types in N
/// tokens per corpus) into `out`, when the rows carry the lexdiv columns.
pub fn write(out: &Path, rows: &[Row], n: u64) -> Result<()> {
    if !present(rows) {
        return Ok(());
    }
    write_atomic(&out.join("lexical_diversity.csv"), csv(rows, n).as_bytes())?;
    let labels: Vec<String> = rows.iter().map(|r| r.label.clone()).collect();
    let values: Vec<f64> = rows
        .iter()
        .map(|r| value(r, "types_at_n").and_then(Val::as_f64).unwrap_or(0.0))
        .collect();
    plots::bars(
        &out.join("lexical_diversity.png"),
        &format!("Expected word types in {n} tokens (rarefaction, lexicalrichness tokens)"),
        "types",
        &labels,
        &values,
        None,
        false,
    )
}
