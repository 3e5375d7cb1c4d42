//! The study's two tables as CSV, Markdown and LaTeX (booktabs, variance in
//! parentheses), with the registered-but-absent corpora listed.

use crate::io::CsvText;
use crate::metrics::Summary;

/// One row of the tables: the metrics of a corpus with its label and group.
#[derive(Debug, Clone)]
pub struct Row {
    /// Corpus id.
    pub id: String,
    /// Table label.
    pub label: String,
    /// Group.
    pub group: String,
    /// The metrics.
    pub summary: Summary,
}

/// A corpus in the registry that could not be read, and why.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Missing {
    /// Corpus id.
    pub id: String,
    /// Table label.
    pub label: String,
    /// Why it is absent.
    pub reason: String,
}

fn f(v: Option<f64>, d: usize) -> String {
    v.map(|x| format!("{x:.d$}")).unwrap_or_else(|| "–".into())
}

/// `complexity.csv`: Kincaid, depth mean, depth variance, #types.
pub fn complexity_csv(rows: &[Row]) -> String {
    let mut out = CsvText::new();
    out.row([
        "id",
        "label",
        "group",
        "kincaid",
        "depth_mean",
        "depth_var",
        "types",
    ]);
    for r in rows {
        let s = &r.summary;
        out.row([
            r.id.clone(),
            r.label.clone(),
            r.group.clone(),
            f(s.kincaid, 4),
            f(s.depth_mean, 4),
            f(s.depth_var, 4),
            s.types.map(|t| t.to_string()).unwrap_or_default(),
        ]);
    }
    out.finish()
}

/// `pos_entropy.csv`: NN, VB, AD entropies.
pub fn entropy_csv(rows: &[Row]) -> String {
    let mut out = CsvText::new();
    out.row([
        "id",
        "label",
        "group",
        "entropy_nn",
        "entropy_vb",
        "entropy_ad",
    ]);
    for r in rows {
        let s = &r.summary;
        out.row([
            r.id.clone(),
            r.label.clone(),
            r.group.clone(),
            f(s.entropy_nn, 4),
            f(s.entropy_vb, 4),
            f(s.entropy_ad, 4),
        ]);
    }
    out.finish()
}

/// `tables.md`: both tables, the lexical diversity table when the rows
/// carry it (`types_at_n` at `lexdiv_n` tokens) and the absent corpora.
pub fn markdown(rows: &[Row], missing: &[Missing], lexdiv_n: u64) -> String {
    let note = syntax_note(rows);
    let mut out = format!("## Dataset complexity\n\n{note}| Dataset | Group | Kincaid | Depth mean (var) | #Types |\n|---|---|---:|---:|---:|\n");
    for r in rows {
        let s = &r.summary;
        out.push_str(&format!(
            "| {} | {} | {} | {} ({}) | {} |\n",
            r.label,
            r.group,
            f(s.kincaid, 2),
            f(s.depth_mean, 2),
            f(s.depth_var, 2),
            s.types.map(|t| t.to_string()).unwrap_or_default()
        ));
    }
    out.push_str(&format!(
        "\n## Entropy per POS family (bits)\n\n{note}| Dataset | NN | VB | AD |\n|---|---:|---:|---:|\n",
    ));
    for r in rows {
        let s = &r.summary;
        out.push_str(&format!(
            "| {} | {} | {} | {} |\n",
            r.label,
            f(s.entropy_nn, 2),
            f(s.entropy_vb, 2),
            f(s.entropy_ad, 2)
        ));
    }
    out.push_str(&super::lexdiv::markdown(rows, lexdiv_n));
    out.push_str(&super::diversity::markdown(rows));
    if !missing.is_empty() {
        out.push_str("\n## Registered but absent\n\n");
        for m in missing {
            out.push_str(&format!("- {} (`{}`): {}\n", m.label, m.id, m.reason));
        }
    }
    out
}

/// The line naming the syntax pipeline(s) behind depth and entropy
/// (`--syntax`), with its blank line; empty when no row ran syntax.
fn syntax_note(rows: &[Row]) -> String {
    let names: std::collections::BTreeSet<&str> = rows
        .iter()
        .filter_map(|r| r.summary.syntax.as_deref())
        .collect();
    if names.is_empty() {
        return String::new();
    }
    let list: Vec<String> = names.iter().map(|n| format!("`{n}`")).collect();
    format!(
        "Depth and entropy from the {} syntax pipeline (`--syntax`).\n\n",
        list.join(" and ")
    )
}

fn tex_escape(s: &str) -> String {
    s.replace('\\', "\\textbackslash{}")
        .replace('&', "\\&")
        .replace('%', "\\%")
        .replace('_', "\\_")
        .replace('#', "\\#")
}

/// One booktabs table, a `\\midrule` between groups.
fn tex_table(
    rows: &[Row],
    caption: &str,
    header: &str,
    cells: impl Fn(&Summary) -> String,
) -> String {
    let align = format!("l{}", "r".repeat(header.matches('&').count()));
    let mut out = format!("\\begin{{table}}[t]\n\\centering\n\\caption{{{caption}}}\n\\begin{{tabular}}{{{align}}}\n\\toprule\n{header} \\\\\n\\midrule\n");
    let mut last_group = None;
    for r in rows {
        if last_group.is_some() && last_group != Some(&r.group) {
            out.push_str("\\midrule\n");
        }
        last_group = Some(&r.group);
        out.push_str(&format!(
            "{} & {} \\\\\n",
            tex_escape(&r.label),
            cells(&r.summary)
        ));
    }
    out.push_str("\\bottomrule\n\\end{tabular}\n\\end{table}\n");
    out
}

/// `tables.tex`: booktabs tables, variance in parentheses as in the study
/// (with the lexical diversity table, `types_at_n` at `lexdiv_n` tokens).
pub fn latex(rows: &[Row], missing: &[Missing], lexdiv_n: u64) -> String {
    let mut out = String::from("% Generated by corplex report. Requires \\usepackage{booktabs}.\n");
    out.push_str(&tex_table(
        rows,
        "Dataset complexity.",
        "Dataset & Kincaid & Depth & \\#Types",
        |s| {
            format!(
                "{} & {} ({}) & {}",
                f(s.kincaid, 2),
                f(s.depth_mean, 2),
                f(s.depth_var, 2),
                s.types.map(|t| t.to_string()).unwrap_or_default()
            )
        },
    ));
    out.push('\n');
    out.push_str(&tex_table(
        rows,
        "Entropy of word use per POS family (bits).",
        "Dataset & NN & VB & AD",
        |s| {
            format!(
                "{} & {} & {}",
                f(s.entropy_nn, 2),
                f(s.entropy_vb, 2),
                f(s.entropy_ad, 2)
            )
        },
    ));
    if super::lexdiv::present(rows) {
        out.push('\n');
        out.push_str(&tex_table(
            rows,
            &format!("Lexical diversity (lexicalrichness tokens; types in {lexdiv_n} tokens)."),
            "Dataset & Types & MTLD & HD-D & MATTR",
            super::lexdiv::latex_cells,
        ));
    }
    if super::diversity::present(rows) {
        out.push('\n');
        out.push_str(&tex_table(
            rows,
            "Dataset diversity (diversity 0.3.1; distinct-2 and near-duplicate share).",
            super::diversity::LATEX_HEADER,
            super::diversity::latex_cells,
        ));
    }
    if !missing.is_empty() {
        out.push_str("% Registered but absent:\n");
        for m in missing {
            out.push_str(&format!("%   {} ({}): {}\n", m.label, m.id, m.reason));
        }
    }
    out
}
