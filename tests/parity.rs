//! Parity with textstat (the peer) on the real corpora in ../shared: the
//! Flesch–Kincaid grade within ±0.01 of `whole_text_terminal_punct_join`,
//! and words, sentences and syllables within 0.5% of its counts.

mod common;
use common::{analyze_json, shared};

fn check(name: &str, spec: &str) {
    let sh = shared();
    let spec = spec
        .replace("$S", &sh.join("corpora").display().to_string())
        .replace("$N", &sh.join("nlp").display().to_string());
    let ours = &analyze_json(&["--metrics", "readability", &format!("{name}={spec}")])[0];
    let peer: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(sh.join(format!("peers/results/{name}.json"))).unwrap(),
    )
    .unwrap();
    let ts = &peer["readability"]["whole_text_terminal_punct_join"];
    assert_eq!(ours["items"], peer["items"], "{name}: items");
    let (k, pk) = (
        ours["kincaid"].as_f64().unwrap(),
        ts["grade_textstat"].as_f64().unwrap(),
    );
    assert!(
        (k - pk).abs() <= 0.01,
        "{name}: kincaid {k} vs textstat {pk}"
    );
    for key in ["words", "sentences", "syllables"] {
        let (a, b) = (ours[key].as_f64().unwrap(), ts[key].as_f64().unwrap());
        assert!(
            (a - b).abs() <= 0.005 * b,
            "{name}: {key} {a} vs textstat {b}"
        );
    }
}

#[test]
fn lima() {
    check("lima_output", "$S/lima/lima.json#output");
    check("lima_instruction", "$S/lima/lima.json#instruction");
    check("lima_all", "$S/lima/lima.json#*");
    check(
        "lima_test_prompts",
        "$S/lima/lima_test.jsonl#conversations.0",
    );
}

#[test]
fn rt1_bridge_openx_robovqa() {
    check("rt1", "$S/rt1/fractal20220817_instructions_multinet.txt");
    check("bridge", "$S/bridge/bridge_oxe_instructions_multinet.txt");
    check(
        "openx_misc",
        "$S/openx_misc/openx_other_instructions_multinet.jsonl#instruction",
    );
    check(
        "robovqa_gt_answers",
        "$S/robovqa/robovqa_gt_answers_400.jsonl#gt_answer",
    );
}

#[test]
#[cfg(feature = "tables")] // TSV/CSV
fn language_table() {
    check(
        "lt_sim",
        "$S/language_table/sim_instructions_block4.tsv,$S/language_table/sim_instructions_block8.tsv,$S/language_table/sim_instructions_nchoosek.tsv",
    );
    check(
        "language_table_play",
        "$S/language_table/play_instructions.tsv",
    );
}

#[test]
fn cost_samples_and_ewt() {
    check(
        "cost_sample_commands",
        "$S/cost/OUTPUT_SAMPLES.md#Command= (.*)",
    );
    check(
        "cost_sample_steps",
        r"$S/cost/OUTPUT_SAMPLES.md#Step \d+\. (.*?) \(ACTION",
    );
    check("ud_ewt", "$N/ud_english_ewt/en_ewt-ud-train.conllu,$N/ud_english_ewt/en_ewt-ud-dev.conllu,$N/ud_english_ewt/en_ewt-ud-test.conllu");
}
