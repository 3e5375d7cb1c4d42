//! Data-parallel gradients on CPU.
//!
//! A small GPT-2 (the planners corplex trains) spends most of a training
//! step in operations too small to split well over cores: each parallel
//! kernel pays a fork and a join, and the other cores wait in between. So
//! a micro-batch is split by rows into one shard per worker instead; each
//! worker runs the forward and backward pass of its shard on its own core
//! with single-threaded kernels, and the shards' gradients are summed in
//! shard order. On this project's 2-core machine that makes a step of the
//! 1.8 M-parameter planner twice as fast (0.185 → 0.095 s at batch 4) as
//! splitting every kernel.
//!
//! The result does not depend on timing: the shards are fixed by the
//! rows' order, each shard's arithmetic runs on one thread, and the sums
//! are taken in a fixed order. It does depend on the number of workers
//! (floating-point sums in another grouping), which a run therefore
//! records in its settings.
//!
//! Single-threaded kernels are chosen through the environment, which is
//! how candle is told: `RAYON_NUM_THREADS=1` (read by candle's matmul on
//! every call) and `CANDLE_NUM_THREADS=1` (read once, when candle's
//! element-wise pool starts). Changing the environment while other threads
//! run is unsound (they may read it at the same time), so it is set once,
//! at process start, by [`start_pool`], before any thread exists; `corplex
//! train` calls it with the resolved shard count. Without it (library use)
//! the shards still give the same losses, with candle's kernels splitting
//! work inside each one-thread worker.

use candle_core::{Device, Tensor, Var};

use crate::lm::data::{Batch, Example};
use crate::lm::gpt2::Gpt2;

/// Parameters above which a model is trained unsharded: its kernels are
/// large enough to split well over cores, and summing shard gradients
/// would cost a pass over every parameter (on 2 cores, when this was
/// chosen: `small`, 124 M, 96 tok/s sharded against 134 unsharded; `tiny`,
/// 11.5 M with GPT-2's vocabulary, 1,381 against 1,240; the 1.8 M planners
/// twice as fast).
pub const SHARD_MAX_PARAMS: usize = 32_000_000;

/// The default shard count: one per core (at most one per example) for
/// models up to [`SHARD_MAX_PARAMS`], else 1.
pub fn auto_shards(n_params: usize, rows: usize) -> usize {
    auto_shards_for(n_params, rows, rayon::current_num_threads())
}

/// [`auto_shards`] for a pool of `threads` threads (which need not exist yet).
pub fn auto_shards_for(n_params: usize, rows: usize, threads: usize) -> usize {
    if n_params > SHARD_MAX_PARAMS {
        1
    } else {
        threads.min(rows).max(1)
    }
}

/// The size rayon gives its global pool when nothing else asks:
/// `RAYON_NUM_THREADS` when set and positive, else the available cores.
/// Reads the environment only, starting no thread.
pub fn default_pool_threads() -> usize {
    std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|s| s.parse::<usize>().ok())
        .filter(|&n| n > 0)
        .unwrap_or_else(|| {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
        })
}

/// Process start-up for training with `shards` shards: with more than one,
/// candle's kernels are made single-threaded (`RAYON_NUM_THREADS=1`, and
/// `CANDLE_NUM_THREADS=1` unless set), then rayon's global pool is started
/// with `threads` threads (so the variable does not shrink it). Must run
/// before any other thread of the process exists, since it sets
/// environment variables; a pool that already exists keeps its size.
pub fn start_pool(threads: usize, shards: usize) {
    if shards > 1 {
        std::env::set_var("RAYON_NUM_THREADS", "1");
        if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
            std::env::set_var("CANDLE_NUM_THREADS", "1");
        }
    }
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build_global();
}

/// Rows of a micro-batch per shard: dealt round-robin, so that shards of
/// length-sorted rows get about the same number of tokens.
pub fn shard_rows(n_rows: usize, workers: usize) -> Vec<Vec<usize>> {
    let w = workers.clamp(1, n_rows.max(1));
    let mut out = vec![Vec::new(); w];
    for r in 0..n_rows {
        out[r % w].push(r);
    }
    out
}

/// Per-token loss sum of a batch's counted targets, divided by `denom`.
pub fn summed_loss(
    model: &Gpt2,
    b: &Batch,
    denom: f64,
    dev: &Device,
) -> candle_core::Result<Tensor> {
    let inputs = Tensor::from_vec(b.inputs.clone(), (b.b, b.t), dev)?;
    let targets = Tensor::from_vec(b.targets.clone(), b.b * b.t, dev)?;
    let mask = Tensor::from_vec(b.mask.clone(), b.b * b.t, dev)?;
    let h = model.hidden(&inputs, None, None, None)?;
    let h = h.reshape((b.b * b.t, ()))?;
    let per_token = crate::lm::ops::head_cross_entropy(&h, model.wte(), &targets)?;
    (per_token * mask)?.sum_all()? / denom
}

/// Loss and detached parameter gradients of one shard.
fn shard_grads(
    model: &Gpt2,
    params: &[(String, Var)],
    b: &Batch,
    denom: f64,
    weight: f64,
    dev: &Device,
) -> candle_core::Result<(f64, Vec<Option<Tensor>>)> {
    let loss = summed_loss(model, b, denom, dev)?;
    let lv = loss.to_scalar::<f32>()? as f64;
    // The weight gradients come from the sink, the rest from candle.
    let (g, mut sunk) = crate::lm::ops::grad_sink::collect(|| (loss * weight)?.backward())?;
    // A variable's gradient can still carry the forward graph (candle
    // detaches only inner nodes): detach, or it would keep it alive.
    let grads = params
        .iter()
        .map(|(_, p)| {
            let from_graph = g.get(p.as_tensor()).map(Tensor::detach);
            Ok(match (sunk.remove(&p.as_tensor().id()), from_graph) {
                (Some(a), Some(b)) => Some((a + b)?),
                (a, b) => a.or(b),
            })
        })
        .collect::<candle_core::Result<_>>()?;
    Ok((lv, grads))
}

/// The workers of data-parallel training.
pub struct Shards {
    pools: Vec<rayon::ThreadPool>,
}

impl std::fmt::Debug for Shards {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Shards")
            .field("workers", &self.pools.len())
            .finish()
    }
}

impl Shards {
    /// `workers` shards per micro-batch (1: no sharding; every kernel is
    /// split over the global thread pool as usual). For single-threaded
    /// kernels in the shards, call [`start_pool`] first, at process start.
    pub fn new(workers: usize) -> candle_core::Result<Shards> {
        let workers = workers.max(1);
        if workers == 1 {
            return Ok(Shards { pools: Vec::new() });
        }
        let pools = (0..workers)
            .map(|i| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(1)
                    .thread_name(move |_| format!("corplex-shard-{i}"))
                    .build()
                    .map_err(|e| candle_core::Error::Msg(format!("worker thread: {e}")))
            })
            .collect::<candle_core::Result<_>>()?;
        Ok(Shards { pools })
    }

    /// Number of shards a micro-batch is split into (at most).
    pub fn workers(&self) -> usize {
        self.pools.len().max(1)
    }

    /// Run `f` on each shard of `ex` (each on its own worker, or inline
    /// with one worker), results in shard order.
    fn each_shard<T: Send>(
        &self,
        ex: &[&Example],
        pad: u32,
        f: impl Fn(&Batch) -> candle_core::Result<T> + Sync,
    ) -> Vec<candle_core::Result<T>> {
        let shards = shard_rows(ex.len(), self.workers());
        let batches: Vec<Batch> = shards
            .iter()
            .map(|rows| {
                let part: Vec<&Example> = rows.iter().map(|&r| ex[r]).collect();
                Batch::new(&part, pad)
            })
            .collect();
        if batches.len() == 1 {
            return vec![f(&batches[0])];
        }
        let f = &f;
        std::thread::scope(|s| {
            let handles: Vec<_> = batches
                .iter()
                .zip(&self.pools)
                .map(|(b, pool)| s.spawn(move || pool.install(|| f(b))))
                .collect();
            handles
                .into_iter()
                .map(|h| {
                    h.join().unwrap_or_else(|_| {
                        Err(candle_core::Error::Msg("a training worker panicked".into()))
                    })
                })
                .collect()
        })
    }

    /// Mean loss over the counted targets of `ex` and the gradients of
    /// `weight ×` that loss, one entry per parameter (`None`: no gradient).
    pub fn loss_and_grads(
        &self,
        model: &Gpt2,
        params: &[(String, Var)],
        ex: &[&Example],
        pad: u32,
        weight: f64,
        dev: &Device,
    ) -> candle_core::Result<(f64, Vec<Option<Tensor>>)> {
        let denom = ex.iter().map(|e| e.n_targets()).sum::<usize>().max(1) as f64;
        let mut loss = 0.0;
        let mut sum: Vec<Option<Tensor>> = vec![None; params.len()];
        for r in self.each_shard(ex, pad, |b| {
            shard_grads(model, params, b, denom, weight, dev)
        }) {
            let (l, grads) = r?;
            loss += l;
            for (acc, g) in sum.iter_mut().zip(grads) {
                *acc = match (acc.take(), g) {
                    (Some(a), Some(g)) => Some((a + g)?),
                    (a, g) => a.or(g),
                };
            }
        }
        Ok((loss, sum))
    }

    /// Summed per-token loss over the counted targets of `ex` and their
    /// number (no gradients).
    pub fn loss_sum(
        &self,
        model: &Gpt2,
        ex: &[&Example],
        pad: u32,
        dev: &Device,
    ) -> candle_core::Result<(f64, usize)> {
        let mut out = (0.0, 0);
        for r in self.each_shard(ex, pad, |b| {
            let l = summed_loss(model, b, 1.0, dev)?
                .detach()
                .to_scalar::<f32>()?;
            Ok((l as f64, b.n_targets()))
        }) {
            let (l, n) = r?;
            out.0 += l;
            out.1 += n;
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lm::gpt2::Config;

    fn setup() -> (Gpt2, Vec<(String, Var)>, Vec<Example>) {
        let cfg = Config {
            vocab_size: 61,
            n_positions: 32,
            n_embd: 24,
            n_layer: 2,
            n_head: 3,
            layer_norm_epsilon: 1e-5,
            n_inner: None,
        };
        let dev = Device::Cpu;
        let w = cfg.init(3, &dev).unwrap();
        let params: Vec<(String, Var)> = cfg
            .params()
            .into_iter()
            .map(|(n, _)| (n.clone(), Var::from_tensor(&w[&n]).unwrap()))
            .collect();
        let t: std::collections::HashMap<String, Tensor> = params
            .iter()
            .map(|(n, v)| (n.clone(), v.as_tensor().clone()))
            .collect();
        let model = Gpt2::from_tensors(cfg, &t).unwrap();
        // Ragged rows with prompts masked: shards pad differently.
        let ex = (0..5u32)
            .map(|r| Example {
                ids: (0..(9 + 3 * r)).map(|i| (i * 7 + r * 11) % 61).collect(),
                loss_from: (r % 3) as usize,
            })
            .collect();
        (model, params, ex)
    }

    #[test]
    fn sharded_gradients_match_the_whole_batch_and_repeat_exactly() {
        let (model, params, ex) = setup();
        let refs: Vec<&Example> = ex.iter().collect();
        let dev = Device::Cpu;
        let run = |workers: usize| {
            Shards::new(workers)
                .unwrap()
                .loss_and_grads(&model, &params, &refs, 0, 0.5, &dev)
                .unwrap()
        };
        let (l1, g1) = run(1);
        for workers in [2, 3] {
            let (l, g) = run(workers);
            assert!((l - l1).abs() < 1e-5, "loss {l} vs {l1}");
            for ((n, _), (a, b)) in params.iter().zip(g1.iter().zip(&g)) {
                let (a, b) = (a.as_ref().unwrap(), b.as_ref().unwrap());
                let d = (a - b).unwrap().abs().unwrap().max_all().unwrap();
                let m = a.abs().unwrap().max_all().unwrap();
                let (d, m) = (d.to_scalar::<f32>().unwrap(), m.to_scalar::<f32>().unwrap());
                assert!(
                    d <= 1e-5 * m.max(1.0),
                    "{n}: {d} (max {m}), {workers} shards"
                );
            }
            // the same shards give bit-identical gradients
            let (l2, g2) = run(workers);
            assert_eq!(l2.to_bits(), l.to_bits());
            for (a, b) in g.iter().zip(&g2) {
                let (a, b) = (a.as_ref().unwrap(), b.as_ref().unwrap());
                assert_eq!(
                    a.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
                    b.flatten_all().unwrap().to_vec1::<f32>().unwrap()
                );
            }
        }
        // validation sums agree too
        let (s1, n1) = Shards::new(1)
            .unwrap()
            .loss_sum(&model, &refs, 0, &dev)
            .unwrap();
        let (s2, n2) = Shards::new(2)
            .unwrap()
            .loss_sum(&model, &refs, 0, &dev)
            .unwrap();
        assert_eq!(n1, n2);
        assert!((s1 - s2).abs() < 1e-4 * s1.abs(), "{s1} vs {s2}");
        assert!((l1 - s1 / n1 as f64).abs() < 1e-5, "{l1} vs {s1}/{n1}");
    }

    #[test]
    fn sunk_weight_gradients_equal_candles_own() {
        let (model, params, ex) = setup();
        let refs: Vec<&Example> = ex.iter().collect();
        let dev = Device::Cpu;
        let (_, sunk) = Shards::new(1)
            .unwrap()
            .loss_and_grads(&model, &params, &refs, 0, 0.5, &dev)
            .unwrap();
        // candle's backward alone: every op returns its gradients
        let denom = refs.iter().map(|e| e.n_targets()).sum::<usize>() as f64;
        let loss = summed_loss(&model, &Batch::new(&refs, 0), denom, &dev).unwrap();
        let plain = (loss * 0.5).unwrap().backward().unwrap();
        for ((n, p), s) in params.iter().zip(&sunk) {
            let a = plain.get(p.as_tensor()).unwrap();
            let s = s.as_ref().unwrap();
            assert_eq!(a.dims(), s.dims(), "{n}");
            let d = (a - s).unwrap().abs().unwrap().max_all().unwrap();
            let m = a.abs().unwrap().max_all().unwrap();
            let (d, m) = (d.to_scalar::<f32>().unwrap(), m.to_scalar::<f32>().unwrap());
            assert!(d <= 1e-6 * m.max(1.0), "{n}: {d} (max {m})");
        }
        // They did come through the sink: both embeddings and the weight and
        // bias of the four linear layers of each of the 2 blocks, none of
        // them in candle's store.
        let loss = summed_loss(&model, &Batch::new(&refs, 0), denom, &dev).unwrap();
        let (g, sunk) = crate::lm::ops::grad_sink::collect(|| loss.backward()).unwrap();
        assert_eq!(sunk.len(), 2 + 8 * 2);
        assert!(sunk.contains_key(&model.wte().id()));
        assert!(g.get(model.wte()).is_none());
        assert!(!crate::lm::ops::grad_sink::active());
    }

    #[test]
    fn rows_are_dealt_round_robin() {
        assert_eq!(shard_rows(5, 2), vec![vec![0, 2, 4], vec![1, 3]]);
        assert_eq!(shard_rows(2, 4), vec![vec![0], vec![1]]);
        assert_eq!(shard_rows(3, 1), vec![vec![0, 1, 2]]);
        assert_eq!(shard_rows(0, 2), vec![Vec::<usize>::new()]);
    }
}
