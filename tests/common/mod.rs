//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The folder with the shared corpora and peer results: `CORPLEX_SHARED`,
/// else `../shared` beside the repository. Tests that need it fail (never
/// skip) when it is missing.
pub fn shared() -> PathBuf {
    let p = std::env::var_os("CORPLEX_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared"));
    assert!(
        p.join("peers/results").is_dir(),
        "shared data not found at {} (set CORPLEX_SHARED)",
        p.display()
    );
    p
}

/// Run the corplex binary.
pub fn corplex(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_corplex"))
        .args(args)
        .output()
        .expect("run corplex")
}

/// Run `analyze --json -q` and return the parsed corpora array.
pub fn analyze_json(args: &[&str]) -> Vec<serde_json::Value> {
    let mut all = vec!["analyze", "--json", "-q"];
    all.extend_from_slice(args);
    let out = corplex(&all);
    assert!(
        out.status.success(),
        "corplex {:?} failed: {}",
        all,
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON on stdout");
    v["corpora"].as_array().expect("corpora array").clone()
}

/// Write a file into a temp dir and return its path.
pub fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// The specs of `../shared/peers/run_diversity.sh` ($S corpora, $N nlp),
/// by the name of the peer result (`results-diversity/NAME.json`).
pub const SPECS: &[(&str, &str)] = &[
    ("rt1", "$S/rt1/fractal20220817_instructions_multinet.txt"),
    ("bridge", "$S/bridge/bridge_oxe_instructions_multinet.txt"),
    ("lt_sim", "$S/language_table/sim_instructions_block4.tsv,$S/language_table/sim_instructions_block8.tsv,$S/language_table/sim_instructions_nchoosek.tsv"),
    ("language_table_play", "$S/language_table/play_instructions.tsv"),
    ("robovqa_gt_answers", "$S/robovqa/robovqa_gt_answers_400.jsonl#gt_answer"),
    ("lima_output", "$S/lima/lima.json#output"),
    ("lima_instruction", "$S/lima/lima.json#instruction"),
    ("lima_all", "$S/lima/lima.json#*"),
    ("lima_test_prompts", "$S/lima/lima_test.jsonl#conversations.0"),
    ("openx_misc", "$S/openx_misc/openx_other_instructions_multinet.jsonl#instruction"),
    ("cost_sample_commands", "$S/cost/OUTPUT_SAMPLES.md#Command= (.*)"),
    ("cost_sample_steps", r"$S/cost/OUTPUT_SAMPLES.md#Step \d+\. (.*?) \(ACTION"),
    ("ud_ewt", "$N/ud_english_ewt/en_ewt-ud-train.conllu,$N/ud_english_ewt/en_ewt-ud-dev.conllu,$N/ud_english_ewt/en_ewt-ud-test.conllu"),
];

/// Peer results whose corpus corplex cannot read with the same spec, with
/// the reason; the test checks that corplex still refuses them (so a new
/// reader moves them into [`SPECS`]).
pub const UNREADABLE: &[(&str, &str, &str)] = &[(
    "ptb_sample",
    "$N/ptb_sample_nltk/combined",
    "a folder of Penn Treebank .mrg files: corplex has no bracketed-tree reader",
)];

/// `spec` with `$S` (shared corpora) and `$N` (shared nlp) resolved under `sh`.
pub fn expand(spec: &str, sh: &std::path::Path) -> String {
    spec.replace("$S", &sh.join("corpora").display().to_string())
        .replace("$N", &sh.join("nlp").display().to_string())
}

/// Every peer result of `results-diversity/` as (name, spec), sorted by
/// name. The specs are [`SPECS`] resolved; each must be the one
/// `run_diversity.sh` (which made the results) gives the corpus. A corpus
/// of [`UNREADABLE`] is first checked to be still refused by `corplex
/// analyze --metrics GROUP` (exit 2); its items are then extracted as the
/// peers' `reference.py` does ([`ptb_items`]) into a text file under
/// `tmp`, one item a line, and that file is its spec. Fails when a result
/// has no spec or fewer than 14 are found. Without the `tables` feature
/// the TSV corpora (Language-Table) are left out: that build has no TSV
/// reader, and the default build checks them.
pub fn peer_corpora(group: &str, tmp: &Path) -> Vec<(String, String)> {
    let sh = shared();
    let dir = sh.join("peers/results-diversity");
    let script = std::fs::read_to_string(sh.join("peers/run_diversity.sh")).unwrap();
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| {
            let p = e.unwrap().path();
            (p.extension()? == "json").then(|| p.file_stem().unwrap().to_string_lossy().into())
        })
        .collect();
    names.sort();
    assert!(names.len() >= 14, "peer results: {names:?}");
    let in_script = |n: &str, spec: &str| {
        let line = format!("\"{n}={}\"", spec.replace('\\', "\\\\"));
        assert!(script.contains(&line), "{line} is not in run_diversity.sh");
    };
    names
        .into_iter()
        .map(|n| {
            if let Some((_, spec, why)) = UNREADABLE.iter().find(|(u, _, _)| *u == n) {
                in_script(&n, spec);
                let spec = expand(spec, &sh);
                let r = corplex(&["analyze", "-q", "--metrics", group, &format!("{n}={spec}")]);
                assert_eq!(
                    r.status.code(),
                    Some(2),
                    "{n} is readable now ({why}): add it to SPECS"
                );
                let items = ptb_items(Path::new(&spec));
                let f = write(tmp, &format!("{n}.txt"), items.join("\n").as_bytes());
                return (n, f.display().to_string());
            }
            let spec = SPECS
                .iter()
                .find(|(s, _)| *s == n)
                .unwrap_or_else(|| panic!("no spec for peer result {n}.json"))
                .1;
            in_script(&n, spec);
            (n, expand(spec, &sh))
        })
        .filter(|(_, spec)| cfg!(feature = "tables") || !spec.contains(".tsv"))
        .collect()
}

/// The items of a folder of `.mrg` files as `reference.py`'s `parse_mrg`
/// gives them: files in name order, one item per top-level bracket, the
/// leaves outside `-NONE-` subtrees joined by single spaces, empty items
/// dropped.
pub fn ptb_items(dir: &Path) -> Vec<String> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no .mrg files in {}", dir.display());
    let mut items = Vec::new();
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        // tokens: brackets and atoms (nltk's `[^\s()]+`)
        let mut toks = Vec::new();
        let mut atom = String::new();
        for c in text.chars() {
            if c == '(' || c == ')' || c.is_whitespace() {
                if !atom.is_empty() {
                    toks.push(std::mem::take(&mut atom));
                }
                if !c.is_whitespace() {
                    toks.push(c.to_string());
                }
            } else {
                atom.push(c);
            }
        }
        // labels of the open nodes; the atom after `(` is its label
        let mut labels: Vec<String> = Vec::new();
        let mut leaves: Vec<&str> = Vec::new();
        let mut i = 0;
        while i < toks.len() {
            match toks[i].as_str() {
                "(" => {
                    let label = match toks.get(i + 1).map(String::as_str) {
                        Some("(") | Some(")") | None => String::new(),
                        Some(l) => {
                            i += 1;
                            l.to_string()
                        }
                    };
                    labels.push(label);
                }
                ")" => {
                    labels.pop().expect("balanced brackets");
                    if labels.is_empty() {
                        let item = leaves.join(" ");
                        if !item.trim().is_empty() {
                            items.push(item.trim().to_string());
                        }
                        leaves.clear();
                    }
                }
                leaf => {
                    if !labels.iter().any(|l| l == "-NONE-") {
                        leaves.push(leaf);
                    }
                }
            }
            i += 1;
        }
        assert!(labels.is_empty(), "{}: unbalanced brackets", f.display());
    }
    items
}

/// `corplex compare NEW --against AGAINST --bootstrap B` on the shared
/// corpora, NEW being `new` written to a file under `dir`: compare.json
/// parsed, and compare.csv.
pub fn compare_json(
    dir: &Path,
    new: &[u8],
    against: &str,
    bootstrap: u32,
) -> (serde_json::Value, String) {
    let f = write(dir, "new.txt", new);
    let out_dir = dir.join("cmp");
    let r = corplex(&[
        "compare",
        f.to_str().unwrap(),
        "--against",
        against,
        "--data",
        shared().join("corpora").to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
        "--bootstrap",
        &bootstrap.to_string(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v = serde_json::from_str(&std::fs::read_to_string(out_dir.join("compare.json")).unwrap())
        .unwrap();
    let csv = std::fs::read_to_string(out_dir.join("compare.csv")).unwrap();
    (v, csv)
}

/// The peer result `results-diversity/NAME.json`.
pub fn peer_result(name: &str) -> serde_json::Value {
    let p = shared().join(format!("peers/results-diversity/{name}.json"));
    serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap()
}

/// `corplex analyze -q --metrics GROUP --out DIR/out SPEC` (which must
/// succeed) and the first corpus's `metrics.csv` row as column → cell.
pub fn analyze_csv_row(dir: &Path, group: &str, spec: &str) -> BTreeMap<String, String> {
    let out = dir.join("out");
    let r = corplex(&[
        "analyze",
        "-q",
        "--metrics",
        group,
        "--out",
        out.to_str().unwrap(),
        spec,
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    assert!(!csv.contains("NaN") && !csv.contains("inf"), "{csv}");
    let mut lines = csv.lines();
    let header = lines.next().unwrap().split(',');
    let row = lines.next().unwrap().split(',');
    header.zip(row).map(|(h, c)| (h.into(), c.into())).collect()
}

/// `corplex report -q` over corpora given as (id, one-item-per-line text):
/// each written to `DIR/data/ID.txt` and registered with its id uppercased
/// as label, group `robotics`. Asserts success; returns the output folder.
pub fn report_of(dir: &Path, corpora: &[(&str, &[u8])]) -> PathBuf {
    let data = dir.join("data");
    std::fs::create_dir_all(&data).unwrap();
    let mut reg = String::new();
    for (id, text) in corpora {
        write(&data, &format!("{id}.txt"), text);
        reg.push_str(&format!(
            "[[corpus]]\nid = \"{id}\"\nlabel = \"{}\"\ngroup = \"robotics\"\nspec = \"{id}.txt\"\nsource = \"test\"\nlicense = \"test\"\ncitation = \"test\"\n\n",
            id.to_uppercase()
        ));
    }
    let reg = write(dir, "registry.toml", reg.as_bytes());
    let out = dir.join("r");
    let r = corplex(&[
        "report",
        "-q",
        "--data",
        data.to_str().unwrap(),
        "--registry",
        reg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    out
}
