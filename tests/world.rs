//! `world generate` and `evaluate` through the binary: byte-identical
//! seeded output, a split with unseen (phrasing, combination) pairs, the
//! COST readers, and scoring of good, illegal, malformed and missing plans.
#![cfg(feature = "planning")]

mod common;

use std::collections::HashSet;
use std::path::Path;

use common::corplex;
use corplex::cost::{Dataset, Step};
use corplex::world::generate::combination_key;
use corplex::world::phrasing::parse_command;
use corplex::world::Family;
use serde_json::{json, Value};

fn generate(dir: &Path, n: &str, seed: &str) {
    let out = corplex(&[
        "world",
        "generate",
        "--n",
        n,
        "--seed",
        seed,
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn pairs(ds: &Dataset) -> Vec<(String, String)> {
    ds.records
        .iter()
        .map(|r| {
            let fam = r.family.as_deref().and_then(Family::parse);
            let (_, p) = parse_command(&r.command, fam)
                .unwrap_or_else(|| panic!("unreadable command {:?}", r.command));
            (p.id.clone(), combination_key(&r.used_objects))
        })
        .collect()
}

#[test]
fn generate_is_seeded_and_the_test_split_is_unseen() {
    let t = tempfile::tempdir().unwrap();
    let (a, b, c) = (t.path().join("a"), t.path().join("b"), t.path().join("c"));
    generate(&a, "1200", "5");
    generate(&b, "1200", "5");
    generate(&c, "1200", "6");
    for f in ["train.json", "test.json", "split.json"] {
        let x = std::fs::read(a.join(f)).unwrap();
        assert_eq!(x, std::fs::read(b.join(f)).unwrap(), "{f} differs");
        assert_ne!(x, std::fs::read(c.join(f)).unwrap(), "{f} ignores the seed");
    }
    let train = Dataset::read(&a.join("train.json")).unwrap();
    let test = Dataset::read(&a.join("test.json")).unwrap();
    assert_eq!(train.place, "tabletop");
    assert_eq!((train.records.len(), test.records.len()), (1080, 120));
    let tr = pairs(&train);
    let te = pairs(&test);
    let train_pairs: HashSet<&(String, String)> = tr.iter().collect();
    let train_phr: HashSet<&String> = tr.iter().map(|p| &p.0).collect();
    let train_comb: HashSet<&String> = tr.iter().map(|p| &p.1).collect();
    let (mut new_phrasing, mut new_combination) = (0, 0);
    for p in &te {
        assert!(
            !train_pairs.contains(p),
            "test pair {p:?} occurs in training"
        );
        let np = !train_phr.contains(&p.0);
        let nc = !train_comb.contains(&p.1);
        assert!(
            np || nc,
            "test item {p:?} has a seen phrasing and a seen combination"
        );
        new_phrasing += np as usize;
        new_combination += (!np && nc) as usize;
    }
    assert!(new_phrasing > 0 && new_combination > 0);
    // No prompt repeats, within or across the splits.
    let mut prompts = HashSet::new();
    for r in train.records.iter().chain(&test.records) {
        assert!(prompts.insert(corplex::cost::prompt_text(&r.objects_on_table, &r.command)));
        // Required objects plus 1-3 distractors.
        assert!(r
            .used_objects
            .iter()
            .all(|u| r.objects_on_table.contains(u)));
        let d = r.objects_on_table.len() - r.used_objects.len();
        assert!(
            (1..=3).contains(&d),
            "{d} distractors in {:?}",
            r.objects_on_table
        );
    }
    let split: Value =
        serde_json::from_slice(&std::fs::read(a.join("split.json")).unwrap()).unwrap();
    assert_eq!(
        split["families"].as_array().unwrap().len(),
        Family::ALL.len()
    );
    assert_eq!(
        split["test_unseen_phrasing"].as_u64().unwrap() as usize
            + split["test_unseen_combination_only"].as_u64().unwrap() as usize,
        120
    );
    // The analysis reader takes the commands.
    let corpora = common::analyze_json(&[&format!("{}#commands", a.join("train.json").display())]);
    assert_eq!(corpora[0]["items"], 1080);
}

fn close(v: &Value, want: f64) {
    let got = v.as_f64().unwrap_or_else(|| panic!("{v} is not a number"));
    assert!((got - want).abs() < 1e-9, "{got} != {want}");
}

fn write_plans(path: &Path, outputs: &[(usize, String)]) {
    let mut s = String::new();
    for (i, o) in outputs {
        s.push_str(&json!({"index": i, "output": o}).to_string());
        s.push('\n');
    }
    std::fs::write(path, s).unwrap();
}

fn lines(steps: &[Step]) -> String {
    steps.iter().map(Step::line).collect::<Vec<_>>().join("\n")
}

fn eval_json(args: &[&str]) -> Value {
    let mut all = vec!["evaluate", "--json"];
    all.extend_from_slice(args);
    let out = corplex(&all);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON")
}

#[test]
fn evaluate_scores_success_executability_format_and_grounding() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("w");
    generate(&dir, "300", "2");
    let test_path = dir.join("test.json");
    let test = Dataset::read(&test_path).unwrap();
    let n = test.records.len();
    assert_eq!(n, 30);
    let reference: Vec<String> = test.records.iter().map(|r| lines(&r.steps)).collect();

    // Every reference plan succeeds.
    let plans = t.path().join("ref.jsonl");
    write_plans(
        &plans,
        &reference.iter().cloned().enumerate().collect::<Vec<_>>(),
    );
    let v = eval_json(&[
        "--dataset",
        test_path.to_str().unwrap(),
        "--plans",
        plans.to_str().unwrap(),
    ]);
    for k in [
        "success_rate",
        "executable_rate",
        "format_valid_rate",
        "grounded_rate",
        "step_ratio",
    ] {
        assert_eq!(v[k], 1.0, "{k}: {v}");
    }
    assert_eq!(v["world_items"], n);

    // 1: PLACE before PICK; 2: malformed; 3: missing; 4: an object not on
    // the table; `goal`: a legal plan that misses the goal (its last move
    // dropped); `pre`: the reference with an LLM-style preamble and end token.
    let goal = (5..n).find(|&i| test.records[i].steps.len() >= 4).unwrap();
    let pre = (5..n).find(|&i| i != goal).unwrap();
    let mut outs: Vec<(usize, String)> = Vec::new();
    for (i, r) in test.records.iter().enumerate() {
        let mut steps = r.steps.clone();
        let o = match i {
            1 => {
                steps.swap(0, 1);
                for (k, s) in steps.iter_mut().enumerate() {
                    s.index = k + 1;
                }
                lines(&steps)
            }
            2 => "Step 1. pick it up".to_string(),
            3 => continue,
            4 => {
                steps[0].targets = vec!["PURPLE CUBE".into()];
                lines(&steps)
            }
            i if i == goal => {
                steps.truncate(steps.len() - 2);
                lines(&steps)
            }
            i if i == pre => format!("Here is the plan:\n{}<|eos|>trailing", reference[i]),
            _ => reference[i].clone(),
        };
        outs.push((i, o));
    }
    let plans = t.path().join("mixed.jsonl");
    write_plans(&plans, &outs);
    let out_dir = t.path().join("report");
    let v = eval_json(&[
        "--dataset",
        test_path.to_str().unwrap(),
        "--plans",
        plans.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    let nf = n as f64;
    close(&v["success_rate"], (nf - 5.0) / nf);
    close(&v["format_valid_rate"], (nf - 2.0) / nf);
    close(&v["grounded_rate"], (nf - 3.0) / nf);
    // The goal-missing plan is executable.
    close(&v["executable_rate"], (nf - 4.0) / nf);
    let families: HashSet<String> = test
        .records
        .iter()
        .filter_map(|r| r.family.clone())
        .collect();
    assert_eq!(v["families"].as_array().unwrap().len(), families.len());

    let failures = std::fs::read_to_string(out_dir.join("failures.csv")).unwrap();
    let rows: Vec<&str> = failures.lines().collect();
    assert_eq!(rows[0], "index,family,reason,output");
    let reason = |i: usize| -> String {
        let v = std::fs::read_to_string(out_dir.join("results.jsonl")).unwrap();
        let line = v.lines().nth(i).unwrap();
        let r: Value = serde_json::from_str(line).unwrap();
        r["reason"].as_str().unwrap_or("").to_string()
    };
    assert_eq!(reason(1), "step 1: placing while the gripper is empty");
    assert!(reason(2).starts_with("format: line 1"), "{}", reason(2));
    assert_eq!(reason(3), "no output");
    assert!(
        reason(4).contains("unknown object \"PURPLE CUBE\""),
        "{}",
        reason(4)
    );
    assert!(reason(goal).starts_with("goal: "), "{}", reason(goal));
    assert_eq!(reason(pre), "");
    assert!(failures.contains("\nno output") || failures.contains(",no output,"));
    // One row per failure (outputs span lines inside quotes).
    let starts = rows
        .iter()
        .filter(|l| {
            l.split(',')
                .next()
                .is_some_and(|x| x.parse::<usize>().is_ok())
        })
        .count();
    assert_eq!(starts, 5, "{failures}");
    for f in ["summary.json", "results.jsonl", "families.csv"] {
        assert!(out_dir.join(f).is_file());
    }
    // The text table names every family and the total.
    let out = corplex(&[
        "evaluate",
        "--dataset",
        test_path.to_str().unwrap(),
        "--plans",
        plans.to_str().unwrap(),
    ]);
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        table.contains("all") && table.contains("success"),
        "{table}"
    );
}

#[test]
fn evaluate_kitchen_reports_format_and_grounding_only() {
    let t = tempfile::tempdir().unwrap();
    let ds = t.path().join("kitchen.json");
    std::fs::write(
        &ds,
        json!({
            "place": "kitchen",
            "objects": ["Tea towel", "Fry pan", "Sink"],
            "high_instructions": ["Clean a fry pan with a tea towel.", "Wash the pan."],
            "steps": [[
                "Step 1. PICK up the tea towel. (ACTION: Pick | TARGET: Tea towel)",
                "Step 2. CLEAN the fry pan. (ACTION: Clean | TARGET: Tea towel, Fry pan)"
            ], ["Step 1. MOVE to the sink. (ACTION: Move | TARGET: Sink)"]],
            "objects_on_table": [["Fry pan", "Tea towel"], ["Fry pan", "Sink"]],
            "used_objects": [["Fry pan", "Tea towel"], ["Fry pan", "Sink"]],
        })
        .to_string(),
    )
    .unwrap();
    let plans = t.path().join("p.jsonl");
    write_plans(
        &plans,
        &[
            (
                0,
                "Step 1. PICK up the tea towel. (ACTION: Pick | TARGET: Tea towel)\nStep 2. WIPE the fry pans. (ACTION: Wipe | TARGET: Tea towel, Fry pans)".into(),
            ),
            (1, "Step 1. TURN ON the faucet. (ACTION: Turn on | TARGET: Faucet)".into()),
        ],
    );
    let v = eval_json(&[
        "--dataset",
        ds.to_str().unwrap(),
        "--plans",
        plans.to_str().unwrap(),
    ]);
    assert_eq!(v["success_rate"], Value::Null);
    assert_eq!(v["executable_rate"], Value::Null);
    assert_eq!(v["world_items"], 0);
    assert_eq!(v["format_valid_rate"], 1.0);
    assert_eq!(v["grounded_rate"], 0.5);
    assert_eq!(v["step_ratio"], 1.0);
}

#[test]
fn bad_plans_files_name_file_line_and_field() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("w");
    generate(&dir, "40", "3");
    let ds = dir.join("test.json");
    let cases: [(&str, &str); 4] = [
        ("{\"index\": 0, \"output\": \"x\"}\n{oops\n", ":2"),
        ("{\"index\": 0}\n", ":1: field `output`"),
        ("{\"index\": 99, \"output\": \"\"}\n", ":1: field `index`"),
        (
            "{\"index\": 1, \"output\": \"\"}\n\n{\"index\": 1, \"output\": \"\"}\n",
            ":3: field `index`",
        ),
    ];
    for (k, (text, want)) in cases.iter().enumerate() {
        let p = t.path().join(format!("bad{k}.jsonl"));
        std::fs::write(&p, text).unwrap();
        let out = corplex(&[
            "evaluate",
            "--dataset",
            ds.to_str().unwrap(),
            "--plans",
            p.to_str().unwrap(),
        ]);
        assert_eq!(out.status.code(), Some(2));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(&format!("bad{k}.jsonl{want}")),
            "case {k}: {err}"
        );
    }
    let out = corplex(&["evaluate", "--dataset", ds.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
}
