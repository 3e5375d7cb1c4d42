//! GPT-2 parity with Hugging Face transformers (fixtures made once by
//! `tests/fixtures/lm/make_fixtures.py`), training, resume and planning.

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
    (a - b)
        .unwrap()
        .abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max(0)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap()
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
    let g = loss.backward().unwrap();
    let grads: HashMap<String, Tensor> = params
        .iter()
        .filter_map(|(n, p)| g.get(p.as_tensor()).map(|t| (n.clone(), t.clone())))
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
    use corplex::lm::bert::{BertConfig, BertTagger};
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
    let pos = corplex::lm::bert::BertPos::load(&fixtures().join("bert")).unwrap();
    let sents = vec![vec![
        "The", "robot", "picks", "up", "the", "red", "block", ".",
    ]];
    let tags = pos.tag(&sents).unwrap();
    assert_eq!(tags[0].len(), 8);
    assert!(tags[0].iter().all(|&t| t < pos.labels().len()));
}
