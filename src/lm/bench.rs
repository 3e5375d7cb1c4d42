//! `corplex bench --peer torch`: GPT-2 training throughput and planning
//! latency, corplex vs PyTorch + transformers timed in the same run on the
//! same shapes (`benches/torch_lm_peer.py`).

use std::collections::HashMap;
use std::path::Path;
use std::process::Command;
use std::time::Instant;

use candle_core::{Device, Tensor, Var};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::error::{Error, Result};
use crate::lm::data::Example;
use crate::lm::gpt2::{Config, Gpt2};
use crate::lm::parallel::{auto_shards, Shards};
use crate::lm::sample::generate_ids;
use crate::lm::train::{clip_scale, AdamW, TrainConfig};
use crate::lm::Sampling;
use crate::nn::cerr;

/// One measured shape.
#[derive(Debug, Clone, Serialize)]
pub struct LmBenchRow {
    /// `train` or `generate`.
    pub mode: String,
    /// Shape name.
    pub shape: String,
    /// Parameters.
    pub params: usize,
    /// Batch × sequence (train) or prompt / new tokens (generate).
    pub work: String,
    /// corplex tokens/s.
    pub corplex_tokens_per_sec: f64,
    /// PyTorch tokens/s (None without a peer).
    pub torch_tokens_per_sec: Option<f64>,
    /// corplex / PyTorch.
    pub ratio: Option<f64>,
    /// corplex time to first token (generate).
    pub corplex_ttft_ms: Option<f64>,
    /// PyTorch time to first token (generate).
    pub torch_ttft_ms: Option<f64>,
}

fn random_ids(n: usize, vocab: usize, seed: u64) -> Vec<u32> {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| r.random_range(0..vocab as u32)).collect()
}

/// Tokens/s of AdamW training steps at `[batch, seq]`, with the trainer's
/// data-parallel shards ([`auto_shards`]).
pub fn time_train(cfg: &Config, batch: usize, seq: usize, steps: usize) -> Result<f64> {
    let dev = Device::Cpu;
    let shards = Shards::new(auto_shards(cfg.n_params(), batch)).map_err(cerr)?;
    let w = cfg.init(0, &dev).map_err(cerr)?;
    let params: Vec<(String, Var)> = cfg
        .params()
        .into_iter()
        .map(|(n, _)| Ok((n.clone(), Var::from_tensor(&w[&n]).map_err(cerr)?)))
        .collect::<Result<_>>()?;
    let t: HashMap<String, Tensor> = params
        .iter()
        .map(|(n, v)| (n.clone(), v.as_tensor().clone()))
        .collect();
    let model = Gpt2::from_tensors(cfg.clone(), &t).map_err(cerr)?;
    let mut opt = AdamW::new(&params, &TrainConfig::default()).map_err(cerr)?;
    let ex: Vec<Example> = (0..batch)
        .map(|i| Example {
            ids: random_ids(seq + 1, cfg.vocab_size, i as u64),
            loss_from: 0,
        })
        .collect();
    let refs: Vec<&Example> = ex.iter().collect();
    let mut step = || -> Result<()> {
        let (_, g) = shards
            .loss_and_grads(&model, &params, &refs, 0, 1.0, &dev)
            .map_err(cerr)?;
        let grads: HashMap<String, Tensor> = params
            .iter()
            .zip(g)
            .filter_map(|((n, _), t)| t.map(|t| (n.clone(), t)))
            .collect();
        let scale = clip_scale(&grads, 1.0).map_err(cerr)?;
        opt.step_scaled(&params, &grads, 5e-4, scale).map_err(cerr)
    };
    // two warm-up steps (the peer takes the same): the first touches the
    // optimizer state, the second settles the allocator
    step()?;
    step()?;
    let t0 = Instant::now();
    for _ in 0..steps {
        step()?;
    }
    Ok((batch * seq * steps) as f64 / t0.elapsed().as_secs_f64())
}

/// (time to first token in ms, tokens/s) of greedy generation with the cache.
pub fn time_generate(cfg: &Config, prompt: usize, new: usize) -> Result<(f64, f64)> {
    let dev = Device::Cpu;
    let model = Gpt2::from_tensors(cfg.clone(), &cfg.init(0, &dev).map_err(cerr)?).map_err(cerr)?;
    let ids = vec![random_ids(prompt, cfg.vocab_size, 9)];
    let s = |n| Sampling {
        max_new_tokens: n,
        ..Sampling::default()
    };
    generate_ids(&model, &ids, &[], 0, &s(4), &dev, None)?;
    let t = Instant::now();
    generate_ids(&model, &ids, &[], 0, &s(1), &dev, None)?;
    let ttft = t.elapsed().as_secs_f64() * 1000.0;
    let t = Instant::now();
    let g = generate_ids(&model, &ids, &[], 0, &s(new), &dev, None)?;
    let tps = g[0].0.len() as f64 / t.elapsed().as_secs_f64();
    Ok((ttft, tps))
}

fn peer(python: &Path, script: &Path, cfg: &Config, extra: &[String]) -> Result<serde_json::Value> {
    let mut cmd = Command::new(python);
    cmd.arg(script)
        .args(["--vocab", &cfg.vocab_size.to_string()])
        .args(["--n-embd", &cfg.n_embd.to_string()])
        .args(["--n-layer", &cfg.n_layer.to_string()])
        .args(["--n-head", &cfg.n_head.to_string()])
        .args(["--n-positions", &cfg.n_positions.to_string()])
        .args(extra);
    let out = cmd
        .output()
        .map_err(|e| Error::Usage(format!("{}: {e}", python.display())))?;
    if !out.status.success() {
        return Err(Error::Other(format!(
            "the PyTorch peer failed: {}",
            String::from_utf8_lossy(&out.stderr)
        )));
    }
    let s = String::from_utf8_lossy(&out.stdout);
    let line = s.lines().last().unwrap_or_default();
    serde_json::from_str(line).map_err(|e| Error::Other(format!("peer output {line:?}: {e}")))
}

/// Run the LM benchmark; `python` is a Python with torch + transformers.
/// Each measurement is taken `repeat` times per side, the two sides
/// alternating, and the best kept (highest tokens/s, lowest time to first
/// token): a few steps of either side vary by tens of percent from run to
/// run on a shared machine.
pub fn run(python: Option<&Path>, out: Option<&Path>, repeat: usize) -> Result<Vec<LmBenchRow>> {
    let repeat = repeat.max(1);
    let best = |a: Option<f64>, b: f64| Some(a.map_or(b, |a| a.max(b)));
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/torch_lm_peer.py");
    let vocab = 50260;
    let tiny = Config::named("tiny", vocab).expect("tiny");
    let small = Config::named("small", vocab).expect("small");
    let mut rows = Vec::new();
    for (name, cfg, batch, seq, steps) in [("tiny", &tiny, 8, 128, 5), ("small", &small, 4, 64, 6)]
    {
        eprintln!("corplex: timing training, {name} [{batch}×{seq}], {repeat} round(s) …");
        let (mut ours, mut theirs) = (None, None);
        for _ in 0..repeat {
            ours = best(ours, time_train(cfg, batch, seq, steps)?);
            if let Some(py) = python {
                let v = peer(
                    py,
                    &script,
                    cfg,
                    &[
                        "--mode".into(),
                        "train".into(),
                        "--batch".into(),
                        batch.to_string(),
                        "--seq".into(),
                        seq.to_string(),
                        "--steps".into(),
                        steps.to_string(),
                    ],
                )?["tokens_per_sec"]
                    .as_f64()
                    .unwrap_or(f64::NAN);
                theirs = best(theirs, v);
            }
        }
        let ours = ours.expect("one round");
        rows.push(LmBenchRow {
            mode: "train".into(),
            shape: name.into(),
            params: cfg.n_params(),
            work: format!("{batch}x{seq}, {steps} steps"),
            corplex_tokens_per_sec: ours,
            torch_tokens_per_sec: theirs,
            ratio: theirs.map(|t| ours / t),
            corplex_ttft_ms: None,
            torch_ttft_ms: None,
        });
    }
    let (prompt, new) = (48, 64);
    eprintln!("corplex: timing generation, small, {repeat} round(s) …");
    let (mut ttft, mut tps) = (f64::INFINITY, 0f64);
    let (mut their_ttft, mut ttps): (Option<f64>, Option<f64>) = (None, None);
    for _ in 0..repeat {
        let (a, b) = time_generate(&small, prompt, new)?;
        ttft = ttft.min(a);
        tps = tps.max(b);
        if let Some(py) = python {
            let v = peer(
                py,
                &script,
                &small,
                &[
                    "--mode".into(),
                    "generate".into(),
                    "--prompt".into(),
                    prompt.to_string(),
                    "--new-tokens".into(),
                    new.to_string(),
                ],
            )?;
            if let Some(t) = v["ttft_ms"].as_f64() {
                their_ttft = Some(their_ttft.map_or(t, |x: f64| x.min(t)));
            }
            if let Some(t) = v["tokens_per_sec"].as_f64() {
                ttps = best(ttps, t);
            }
        }
    }
    rows.push(LmBenchRow {
        mode: "generate".into(),
        shape: "small".into(),
        params: small.n_params(),
        work: format!("prompt {prompt}, {new} new tokens, greedy, KV cache"),
        corplex_tokens_per_sec: tps,
        torch_tokens_per_sec: ttps,
        ratio: ttps.map(|t| tps / t),
        corplex_ttft_ms: Some(ttft),
        torch_ttft_ms: their_ttft,
    });
    for r in &rows {
        println!(
            "{:8} {:6} {:>11} params  {:28} corplex {:>9.1} tok/s  torch {:>9}  ratio {:>5}{}",
            r.mode,
            r.shape,
            r.params,
            r.work,
            r.corplex_tokens_per_sec,
            r.torch_tokens_per_sec
                .map(|t| format!("{t:.1}"))
                .unwrap_or("-".into()),
            r.ratio.map(|t| format!("{t:.2}")).unwrap_or("-".into()),
            match (r.corplex_ttft_ms, r.torch_ttft_ms) {
                (Some(a), Some(b)) => format!("  TTFT {a:.1} ms vs {b:.1} ms"),
                (Some(a), None) => format!("  TTFT {a:.1} ms"),
                _ => String::new(),
            }
        );
    }
    if let Some(p) = out {
        let s = serde_json::to_string_pretty(&rows).expect("json");
        crate::io::write_atomic(p, s.as_bytes())?;
    }
    Ok(rows)
}
