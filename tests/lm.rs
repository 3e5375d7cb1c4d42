//! GPT-2 parity with Hugging Face transformers (fixtures made once by
//! `tests/fixtures/lm/make_fixtures.py`), training, resume and planning.
#![cfg(feature = "planning")]

mod common;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor, Var};
use corplex::lm::data::{Batch, Example};
use corplex::lm::gpt2::{Config, Gpt2};
use corplex::lm::train::{batch_loss, AdamW, TrainConfig};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/lm")
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
    corplex::nn::ops::max_abs_diff(a, b).unwrap()
}

fn load_fixture() -> (Config, HashMap<String, Tensor>, HashMap<String, Tensor>) {
    let dev = Device::Cpu;
    let dir = fixtures().join("gpt2");
    let config = corplex::lm::model_dir::load_config(&dir).unwrap();
    let w = candle_core::safetensors::load(dir.join("model.safetensors"), &dev).unwrap();
    assert!(
        w.keys().all(|k| k.starts_with("transformer.")),
        "fixture has the HF prefix"
    );
    let exp =
        candle_core::safetensors::load(fixtures().join("gpt2_expected.safetensors"), &dev).unwrap();
    (config, w, exp)
}

#[test]
fn gpt2_logits_match_transformers() {
    let (config, w, exp) = load_fixture();
    let model = Gpt2::from_tensors(config, &w).unwrap();
    let ids = exp["input_ids"].to_dtype(candle_core::DType::U32).unwrap();
    let logits = model.forward(&ids, None, None, None).unwrap();
    let d = max_abs_diff(&logits, &exp["logits"]);
    assert!(d < 1e-4, "max |Δlogit| = {d}");
}

#[test]
fn gpt2_adamw_step_matches_pytorch() {
    let (config, w, exp) = load_fixture();
    let params: Vec<(String, Var)> = config
        .params()
        .into_iter()
        .map(|(n, _)| {
            let t = &w[&format!("transformer.{n}")];
            (n, Var::from_tensor(t).unwrap())
        })
        .collect();
    let tensors: HashMap<String, Tensor> = params
        .iter()
        .map(|(n, v)| (n.clone(), v.as_tensor().clone()))
        .collect();
    let model = Gpt2::from_tensors(config, &tensors).unwrap();
    let ids: Vec<Vec<u32>> = exp["input_ids"]
        .to_dtype(candle_core::DType::U32)
        .unwrap()
        .to_vec2()
        .unwrap();
    let ex: Vec<Example> = ids
        .into_iter()
        .map(|ids| Example { ids, loss_from: 0 })
        .collect();
    let refs: Vec<&Example> = ex.iter().collect();
    let batch = Batch::new(&refs, 0);
    let loss = batch_loss(&model, &batch, &Device::Cpu).unwrap();
    let lv = loss.to_scalar::<f32>().unwrap();
    let want = exp["loss"].to_vec1::<f32>().unwrap()[0];
    assert!((lv - want).abs() < 1e-5, "loss {lv} vs {want}");
    // The gradients as the trainer takes them (weights through the
    // gradient sink), checked against candle's own backward first.
    let (tl, tg) = corplex::lm::parallel::Shards::new(1)
        .unwrap()
        .loss_and_grads(&model, &params, &refs, 0, 1.0, &Device::Cpu)
        .unwrap();
    assert!((tl as f32 - lv).abs() < 1e-6, "trainer loss {tl} vs {lv}");
    let g = loss.backward().unwrap();
    for ((n, p), t) in params.iter().zip(&tg) {
        let d = max_abs_diff(g.get(p.as_tensor()).unwrap(), t.as_ref().unwrap());
        assert!(d < 1e-6, "{n}: trainer gradient differs by {d}");
    }
    let grads: HashMap<String, Tensor> = params
        .iter()
        .zip(tg)
        .filter_map(|((n, _), t)| t.map(|t| (n.clone(), t)))
        .collect();
    assert_eq!(grads.len(), params.len());
    let cfg = TrainConfig {
        weight_decay: 0.1,
        ..TrainConfig::default()
    };
    let mut opt = AdamW::new(&params, &cfg).unwrap();
    opt.step(&params, &grads, 1e-3).unwrap();
    if let Ok(dump) = std::env::var("CORPLEX_DUMP_STEP") {
        let m: HashMap<String, Tensor> = params
            .iter()
            .map(|(n, p)| (n.clone(), p.as_tensor().clone()))
            .chain(grads.iter().map(|(n, g)| (format!("grad.{n}"), g.clone())))
            .collect();
        candle_core::safetensors::save(&m, dump).unwrap();
    }
    let mut worst = (0f32, String::new());
    let e = 32; // n_embd of the fixture
    for (n, p) in &params {
        let (mut ours, mut want) = (p.as_tensor().clone(), exp[&format!("after.{n}")].clone());
        if n.ends_with("attn.c_attn.bias") {
            // The key bias shifts every score of a query equally, so softmax
            // cancels it: its gradient is exactly 0 in exact arithmetic and
            // both frameworks return rounding noise (~1e-9) that AdamW's
            // first step, g/(|g|+eps), turns into ±lr. Compare q and v only.
            let pick = |t: &Tensor| {
                Tensor::cat(
                    &[t.narrow(0, 0, e).unwrap(), t.narrow(0, 2 * e, e).unwrap()],
                    0,
                )
                .unwrap()
            };
            ours = pick(&ours);
            want = pick(&want);
        }
        let d = max_abs_diff(&ours, &want);
        if d > worst.0 {
            worst = (d, n.clone());
        }
    }
    assert!(
        worst.0 < 1e-5,
        "max |Δweight| after one AdamW step = {} ({})",
        worst.0,
        worst.1
    );
}

#[test]
fn bert_token_classification_logits_match_transformers() {
    use corplex::nn::bert::{BertConfig, BertTagger};
    let dev = Device::Cpu;
    let dir = fixtures().join("bert");
    let config: BertConfig =
        serde_json::from_str(&std::fs::read_to_string(dir.join("config.json")).unwrap()).unwrap();
    let w = candle_core::safetensors::load(dir.join("model.safetensors"), &dev).unwrap();
    let model = BertTagger::from_tensors(config, &w).unwrap();
    assert_eq!(model.labels[0], "NN");
    let exp =
        candle_core::safetensors::load(fixtures().join("bert_expected.safetensors"), &dev).unwrap();
    let ids = exp["input_ids"].to_dtype(candle_core::DType::U32).unwrap();
    let mask = exp["attention_mask"]
        .to_dtype(candle_core::DType::U32)
        .unwrap();
    let logits = model.forward(&ids, &mask).unwrap();
    // Only unpadded positions are compared (padding rows are undefined).
    let m: Vec<Vec<u32>> = mask.to_vec2().unwrap();
    let got: Vec<Vec<Vec<f32>>> = logits.to_vec3().unwrap();
    let want: Vec<Vec<Vec<f32>>> = exp["logits"].to_vec3().unwrap();
    let mut worst = 0f32;
    for b in 0..m.len() {
        for t in 0..m[b].len() {
            if m[b][t] == 1 {
                for k in 0..got[b][t].len() {
                    worst = worst.max((got[b][t][k] - want[b][t][k]).abs());
                }
            }
        }
    }
    assert!(worst < 1e-4, "max |Δlogit| = {worst}");
}

#[test]
fn bert_pos_backend_tags_words_from_a_folder() {
    let pos = corplex::nn::bert::BertPos::load(&fixtures().join("bert")).unwrap();
    // Row 0 of the fixture is exactly this sentence's WordPiece ids:
    // [CLS] the robot pick ##s up the red block [SEP].
    let sents = vec![vec!["The", "robot", "picks", "up", "the", "red", "block"]];
    let tags = pos.tag(&sents).unwrap();
    let exp =
        candle_core::safetensors::load(fixtures().join("bert_expected.safetensors"), &Device::Cpu)
            .unwrap();
    let want: Vec<Vec<u32>> = exp["logits"]
        .argmax(candle_core::D::Minus1)
        .unwrap()
        .to_vec2()
        .unwrap();
    let first_pieces = [1, 2, 3, 5, 6, 7, 8];
    let want: Vec<usize> = first_pieces.iter().map(|&p| want[0][p] as usize).collect();
    assert_eq!(tags[0], want);
}

/// A small command-steps dataset (JSONL of COST records) in `dir`.
fn tiny_dataset(dir: &Path, n: usize) -> PathBuf {
    let colours = ["Red", "Green", "Blue", "Yellow"];
    let shapes = ["star", "moon", "square", "circle"];
    let mut s = String::new();
    for i in 0..n {
        let c = colours[i % 4];
        let sh = shapes[(i / 4) % 4];
        let b = colours[(i / 16 + i) % 4];
        let block = format!("{c} {sh} block");
        let bowl = format!("{b} bowl");
        let rec = serde_json::json!({
            "objects_on_table": [block, bowl, format!("{} cube", colours[(i + 1) % 4])],
            "used_objects": [block, bowl],
            "command": format!("Put the {} in the {}.", block.to_lowercase(), bowl.to_lowercase()),
            "steps": [
                {"index": 1, "text": format!("PICK up the {}.", block.to_uppercase()), "action": "PICK", "targets": [block.to_uppercase()]},
                {"index": 2, "text": format!("PLACE it in the {}.", bowl.to_uppercase()), "action": "PLACE", "targets": [bowl.to_uppercase()]}
            ]
        });
        s.push_str(&rec.to_string());
        s.push('\n');
    }
    let p = dir.join("data.jsonl");
    std::fs::write(&p, s).unwrap();
    p
}

const SMALL: &[&str] = &[
    "--size",
    "tiny",
    "--n-embd",
    "32",
    "--n-layer",
    "1",
    "--n-head",
    "2",
    "--n-positions",
    "128",
    "--train-tokenizer",
    "--vocab-size",
    "300",
    "--batch-size",
    "8",
    "--warmup-steps",
    "3",
    "--epochs",
    "3",
    "--seed",
    "5",
    "--lr",
    "3e-3",
    "-q",
];

fn train_cmd(data: &Path, out: &Path, extra: &[&str]) -> Vec<String> {
    let mut a: Vec<String> = vec![
        "train".into(),
        "--data".into(),
        data.display().to_string(),
        "--out".into(),
        out.display().to_string(),
    ];
    a.extend(SMALL.iter().map(|s| s.to_string()));
    a.extend(extra.iter().map(|s| s.to_string()));
    a
}

fn run_ok(args: &[String]) -> String {
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = common::corplex(&refs);
    assert!(
        out.status.success(),
        "corplex {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// metrics.csv without the wall-clock column.
fn curve(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("metrics.csv"))
        .unwrap()
        .lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string())
        .collect()
}

#[test]
fn trains_plans_and_resumes_after_sigkill() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tiny_dataset(tmp.path(), 96);
    // Uninterrupted run.
    let a = tmp.path().join("a");
    run_ok(&train_cmd(&data, &a, &["--checkpoint-every", "4"]));
    let ca = curve(&a);
    assert_eq!(ca[0], "step,epoch,train_loss,val_loss,lr,tokens");
    let losses: Vec<f64> = ca[1..]
        .iter()
        .map(|l| l.split(',').nth(2).unwrap().parse().unwrap())
        .collect();
    assert!(losses.len() >= 30, "{} steps", losses.len());
    assert!(
        losses.last().unwrap() < &(losses[0] * 0.7),
        "loss did not fall: {losses:?}"
    );
    for f in [
        "config.json",
        "model.safetensors",
        "tokenizer.json",
        "train_config.json",
    ] {
        assert!(a.join(f).exists(), "{f} missing");
    }
    // Same run killed with SIGKILL once a checkpoint exists, then resumed.
    let b = tmp.path().join("b");
    let args = train_cmd(&data, &b, &["--checkpoint-every", "4"]);
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_corplex"))
        .args(&args)
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    loop {
        let s = std::fs::read_to_string(b.join("checkpoint.json")).unwrap_or_default();
        let step = serde_json::from_str::<serde_json::Value>(&s)
            .ok()
            .and_then(|v| v["step"].as_u64())
            .unwrap_or(0);
        if step >= 8 {
            break;
        }
        if let Ok(Some(st)) = child.try_wait() {
            panic!("training ended ({st}) before it could be killed");
        }
        assert!(t0.elapsed().as_secs() < 600, "no checkpoint appeared");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let mut resume = args.clone();
    resume.push("--resume".into());
    run_ok(&resume);
    assert_eq!(
        curve(&b),
        ca,
        "the resumed loss curve differs from the uninterrupted one"
    );
    assert_eq!(
        std::fs::read(a.join("model.safetensors")).unwrap(),
        std::fs::read(b.join("model.safetensors")).unwrap(),
        "resumed weights differ"
    );
    // The resumed run kept the saved config, its resolved warmup included.
    let saved: serde_json::Value =
        serde_json::from_slice(&std::fs::read(b.join("train_config.json")).unwrap()).unwrap();
    assert_eq!(saved["warmup_steps"], 3);
    assert_eq!(saved["warmup_resolved"], 3);
    assert_eq!(
        std::fs::read(a.join("train_config.json")).unwrap(),
        std::fs::read(b.join("train_config.json")).unwrap()
    );
    // A second run into the same folder without --resume is refused.
    let again = common::corplex(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(again.status.code(), Some(2));

    // Planning: JSON output with parsed steps; a batch file; deterministic.
    let plan = |extra: &[&str]| {
        let mut v = vec![
            "plan".to_string(),
            "--model".into(),
            a.display().to_string(),
            "--json".into(),
        ];
        v.extend(extra.iter().map(|s| s.to_string()));
        run_ok(&v)
    };
    let one = plan(&[
        "--objects",
        "Red star block, Blue bowl, Green cube",
        "--command",
        "Put the red star block in the blue bowl.",
        "--max-new-tokens",
        "60",
    ]);
    let v: serde_json::Value = serde_json::from_str(one.trim()).unwrap();
    assert_eq!(v["objects"][1], "Blue bowl");
    assert!(v["completion_tokens"].as_u64().unwrap() > 0);
    assert!(v["steps"].is_array());
    let batch = tmp.path().join("in.jsonl");
    std::fs::write(
        &batch,
        "{\"objects\": [\"Red star block\", \"Blue bowl\"], \"command\": \"Put the red star block in the blue bowl.\"}\n{\"objects\": \"Green moon block, Red bowl, Yellow cube, Blue cube\", \"command\": \"Put the green moon block in the red bowl and leave the cubes where they are.\"}\n",
    )
    .unwrap();
    let sampled = [
        "--temperature",
        "0.9",
        "--top-k",
        "20",
        "--top-p",
        "0.95",
        "--seed",
        "4",
        "--max-new-tokens",
        "40",
    ];
    let mut args_b = vec!["--batch", batch.to_str().unwrap()];
    args_b.extend_from_slice(&sampled);
    let out1 = plan(&args_b);
    assert_eq!(out1.lines().count(), 2);
    assert_eq!(out1, plan(&args_b), "seeded sampling is not deterministic");
    // Greedy: a left-padded batch gives each prompt the output it gets alone.
    let batched = plan(&["--batch", batch.to_str().unwrap(), "--max-new-tokens", "40"]);
    let alone = plan(&[
        "--objects",
        "Red star block, Blue bowl",
        "--command",
        "Put the red star block in the blue bowl.",
        "--max-new-tokens",
        "40",
    ]);
    let first: serde_json::Value = serde_json::from_str(batched.lines().next().unwrap()).unwrap();
    let alone: serde_json::Value = serde_json::from_str(alone.trim()).unwrap();
    assert_eq!(
        first["output"], alone["output"],
        "padding changed the output"
    );

    // Grounded decoding: whatever the (barely trained) model samples, every
    // object it names is on the table.
    assert!(a.join("objects.json").exists(), "objects.json missing");
    let table = ["Red star block", "Blue bowl", "Green cube"];
    for seed in ["1", "2", "3"] {
        let g = plan(&[
            "--objects",
            &table.join(", "),
            "--command",
            "Put the red star block in the blue bowl.",
            "--max-new-tokens",
            "80",
            "--temperature",
            "1.0",
            "--seed",
            seed,
            "--grounded",
        ]);
        let v: serde_json::Value = serde_json::from_str(g.trim()).unwrap();
        let out = v["output"].as_str().unwrap();
        let words: Vec<String> = out
            .split(|c: char| !c.is_ascii_alphabetic())
            .filter(|w| !w.is_empty())
            .map(|w| w.to_ascii_lowercase())
            .collect();
        for (i, w) in words.iter().enumerate() {
            if ["red", "yellow", "green", "blue"].contains(&w.as_str()) {
                let named = table.iter().any(|t| {
                    let tw: Vec<String> = t.split(' ').map(|x| x.to_ascii_lowercase()).collect();
                    words.len() >= i + tw.len() && words[i..i + tw.len()] == tw[..]
                });
                assert!(
                    named,
                    "grounded output names an absent object at word {i}: {out}"
                );
            }
        }
    }
}

/// The learning rates of metrics.csv, one per optimizer step.
fn lrs(dir: &Path) -> Vec<f64> {
    curve(dir)[1..]
        .iter()
        .map(|l| l.split(',').nth(4).unwrap().parse().unwrap())
        .collect()
}

#[test]
fn warmup_is_a_share_of_the_runs_steps_unless_given() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tiny_dataset(tmp.path(), 96);
    // SMALL without its --warmup-steps
    let args = |out: &Path, extra: &[&str]| {
        let mut a = train_cmd(&data, out, extra);
        let i = a.iter().position(|s| s == "--warmup-steps").unwrap();
        a.drain(i..i + 2);
        a
    };
    let config = |out: &Path| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(out.join("train_config.json")).unwrap()).unwrap()
    };
    // 13 steps at the default ratio 0.1: ⌈1.3⌉ = 2 warmup steps (rounding
    // up; round() would give 1), so step 2 is at the peak 3e-3
    let a = tmp.path().join("a");
    run_ok(&args(&a, &["--max-steps", "13"]));
    let c = config(&a);
    assert_eq!(c["warmup_ratio"], 0.1);
    assert_eq!(c["warmup_steps"], serde_json::Value::Null);
    assert_eq!(c["warmup_resolved"], 2);
    let lr = lrs(&a);
    assert_eq!(lr.len(), 13);
    assert!((lr[0] - 1.5e-3).abs() < 1e-9, "{lr:?}");
    assert!((lr[1] - 3e-3).abs() < 1e-9, "{lr:?}");
    // then linear decay to 0 at step 13, from the peak at step 3
    assert!(lr[3] < lr[2] && lr[12] > 0.0, "{lr:?}");
    // another ratio
    let b = tmp.path().join("b");
    run_ok(&args(&b, &["--max-steps", "13", "--warmup-ratio", "0.5"]));
    assert_eq!(config(&b)["warmup_resolved"], 7);
    assert!((lrs(&b)[6] - 3e-3).abs() < 1e-9);
    // --warmup-steps overrides the ratio
    let o = tmp.path().join("o");
    run_ok(&args(
        &o,
        &[
            "--max-steps",
            "13",
            "--warmup-ratio",
            "0.5",
            "--warmup-steps",
            "4",
        ],
    ));
    let c = config(&o);
    assert_eq!(
        (c["warmup_steps"].clone(), c["warmup_resolved"].clone()),
        (4.into(), 4.into())
    );
    let lr = lrs(&o);
    assert!(
        (lr[2] - 2.25e-3).abs() < 1e-9 && (lr[3] - 3e-3).abs() < 1e-9,
        "{lr:?}"
    );
    // a ratio outside [0, 1] is a usage error
    let bad = args(&tmp.path().join("bad"), &["--warmup-ratio", "1.5"]);
    let out = common::corplex(&bad.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("between 0 and 1"));
}

#[test]
fn non_finite_loss_stops_with_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tiny_dataset(tmp.path(), 32);
    let out = tmp.path().join("nan");
    let mut args = train_cmd(&data, &out, &["--clip", "0"]);
    let lr = args.iter().position(|a| a == "--lr").unwrap();
    args[lr + 1] = "1e30".into();
    let o = common::corplex(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("non-finite training loss"), "{err}");
}

#[test]
fn bad_training_data_names_file_and_line() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("bad.jsonl");
    std::fs::write(
        &p,
        "{\"objects_on_table\": [], \"command\": \"x\", \"steps\": []}\n{not json\n",
    )
    .unwrap();
    let o = common::corplex(&[
        "train",
        "--data",
        p.to_str().unwrap(),
        "--out",
        tmp.path().join("o").to_str().unwrap(),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bad.jsonl:2"), "{err}");
}

#[test]
fn analyze_with_the_bert_tagger() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("t.txt");
    std::fs::write(
        &p,
        "The robot picks up the red block.\nPut the blue cube on the table slowly.\n",
    )
    .unwrap();
    let bert = format!("bert:{}", fixtures().join("bert").display());
    let with_bert = common::analyze_json(&[p.to_str().unwrap(), "--tagger", &bert]);
    let with_perceptron = common::analyze_json(&[p.to_str().unwrap()]);
    assert_eq!(with_bert[0]["words"], with_perceptron[0]["words"]);
    assert!(with_bert[0]["entropy_vb"].is_number());
    // The random fixture model tags differently from the trained perceptron.
    assert_ne!(
        (
            with_bert[0]["entropy_nn"].clone(),
            with_bert[0]["entropy_ad"].clone()
        ),
        (
            with_perceptron[0]["entropy_nn"].clone(),
            with_perceptron[0]["entropy_ad"].clone()
        )
    );
    let o = common::corplex(&[
        "analyze",
        p.to_str().unwrap(),
        "--tagger",
        "bert:/nonexistent",
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no config.json"));
}
