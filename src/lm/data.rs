//! Training examples: COST records → the study's text → token ids with a
//! loss mask; the seeded 98/2 split and padded batches.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::cost::{prompt_text, training_text, Dataset};
use crate::error::{Error, Result};
use crate::lm::tokenizer::Bpe;

/// Which tokens the loss is taken on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LossOn {
    /// Every token, as in the study.
    All,
    /// Only the step lines and `<|eos|>` (the prompt is masked).
    Steps,
}

crate::named::command_names!(LossOn, "loss", {
    All => "all", "Every token, as in the study",
    Steps => "steps", "Only the step lines and `<|eos|>` (the prompt is masked)",
});

/// One tokenized example.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Example {
    /// Token ids (starting with `<|sos|>`, ending with `<|eos|>` unless truncated).
    pub ids: Vec<u32>,
    /// Index of the first id whose prediction counts in the loss (0 or the
    /// prompt length).
    pub loss_from: usize,
}

impl Example {
    /// Targets whose prediction counts in the loss (as [`Batch::new`]
    /// masks them: target `i` is token `i + 1`, counted from `loss_from`).
    pub fn n_targets(&self) -> usize {
        self.ids.len().saturating_sub(self.loss_from.max(1))
    }
}

/// Columns of a batch of `ex`: the longest example minus one (at least 1).
pub fn batch_width(ex: &[&Example]) -> usize {
    ex.iter()
        .map(|e| e.ids.len().saturating_sub(1))
        .max()
        .unwrap_or(0)
        .max(1)
}

/// The study's training texts of a dataset (records without steps skipped).
pub fn texts(ds: &Dataset) -> Vec<String> {
    ds.records
        .iter()
        .filter(|r| !r.steps.is_empty())
        .map(training_text)
        .collect()
}

/// Tokenize every record with steps; `max_len` truncates.
pub fn examples(ds: &Dataset, tok: &Bpe, max_len: usize, loss: LossOn) -> Result<Vec<Example>> {
    let mut out = Vec::new();
    for r in ds.records.iter().filter(|r| !r.steps.is_empty()) {
        let mut ids = tok.encode(&training_text(r))?;
        ids.truncate(max_len);
        let loss_from = match loss {
            LossOn::All => 0,
            LossOn::Steps => tok
                .encode(&prompt_text(&r.objects_on_table, &r.command))?
                .len()
                .min(ids.len()),
        };
        out.push(Example { ids, loss_from });
    }
    if out.is_empty() {
        return Err(Error::Usage(
            "the dataset has no record with steps to train on".into(),
        ));
    }
    Ok(out)
}

/// Seeded split: (train, validation) indices, validation ≈ `val_frac` of the
/// examples (at least one when there are two or more).
pub fn split(n: usize, val_frac: f64, seed: u64) -> (Vec<usize>, Vec<usize>) {
    let mut idx: Vec<usize> = (0..n).collect();
    idx.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    let mut n_val = (n as f64 * val_frac).round() as usize;
    if n >= 2 {
        n_val = n_val.clamp(1, n - 1);
    } else {
        n_val = 0;
    }
    let val = idx[..n_val].to_vec();
    let mut train = idx[n_val..].to_vec();
    train.sort_unstable();
    (train, val)
}

/// The order of training examples in an epoch (seeded by seed and epoch).
pub fn epoch_order(train: &[usize], seed: u64, epoch: usize) -> Vec<usize> {
    let mut order = train.to_vec();
    let mut rng =
        ChaCha8Rng::seed_from_u64(seed ^ (0x9E37_79B9_7F4A_7C15u64.wrapping_mul(epoch as u64 + 1)));
    order.shuffle(&mut rng);
    order
}

/// The micro-batches of an epoch: the seeded epoch order, cut into pools of
/// 64 batches, each pool sorted by length (so a batch pads little), cut into
/// batches, and the batches shuffled (seeded).
pub fn epoch_batches(
    train: &[usize],
    lens: &[usize],
    batch: usize,
    seed: u64,
    epoch: usize,
) -> Vec<Vec<usize>> {
    let order = epoch_order(train, seed, epoch);
    let batch = batch.max(1);
    let mut out: Vec<Vec<usize>> = Vec::new();
    for pool in order.chunks(batch * 64) {
        let mut p = pool.to_vec();
        p.sort_by_key(|&i| std::cmp::Reverse(lens[i]));
        out.extend(p.chunks(batch).map(<[usize]>::to_vec));
    }
    let mut rng =
        ChaCha8Rng::seed_from_u64(seed.wrapping_add(0x5851_F42D_4C95_7F2D ^ epoch as u64));
    out.shuffle(&mut rng);
    out
}

/// A padded batch: inputs `[B, T]`, targets `[B, T]` and a 0/1 loss mask.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// Rows.
    pub b: usize,
    /// Columns (longest example minus one).
    pub t: usize,
    /// Input ids, row-major.
    pub inputs: Vec<u32>,
    /// Next-token targets, row-major.
    pub targets: Vec<u32>,
    /// 1 where the target counts.
    pub mask: Vec<f32>,
}

impl Batch {
    /// Build from examples, right-padded with `pad`.
    pub fn new(ex: &[&Example], pad: u32) -> Batch {
        let t = batch_width(ex);
        let b = ex.len();
        let mut inputs = vec![pad; b * t];
        let mut targets = vec![pad; b * t];
        let mut mask = vec![0f32; b * t];
        for (r, e) in ex.iter().enumerate() {
            for i in 0..e.ids.len().saturating_sub(1) {
                inputs[r * t + i] = e.ids[i];
                targets[r * t + i] = e.ids[i + 1];
                // Target i is token i+1: it counts once token i+1 is past the prompt.
                if i + 1 >= e.loss_from.max(1) {
                    mask[r * t + i] = 1.0;
                }
            }
        }
        Batch {
            b,
            t,
            inputs,
            targets,
            mask,
        }
    }

    /// Tokens whose prediction counts.
    pub fn n_targets(&self) -> usize {
        self.mask.iter().filter(|&&m| m > 0.0).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_is_seeded_and_disjoint() {
        let (t, v) = split(100, 0.02, 7);
        assert_eq!(v.len(), 2);
        assert_eq!(t.len(), 98);
        assert!(v.iter().all(|i| !t.contains(i)));
        assert_eq!(split(100, 0.02, 7), (t, v));
        assert_ne!(
            epoch_order(&[0, 1, 2, 3, 4, 5], 1, 0),
            epoch_order(&[0, 1, 2, 3, 4, 5], 1, 1)
        );
    }

    #[test]
    fn batch_masks_padding_and_prompt() {
        let a = Example {
            ids: vec![1, 2, 3, 4],
            loss_from: 2,
        };
        let b = Example {
            ids: vec![1, 5],
            loss_from: 0,
        };
        let bt = Batch::new(&[&a, &b], 0);
        assert_eq!((bt.b, bt.t), (2, 3));
        assert_eq!(bt.inputs, vec![1, 2, 3, 1, 0, 0]);
        assert_eq!(bt.targets, vec![2, 3, 4, 5, 0, 0]);
        assert_eq!(bt.mask, vec![0.0, 1.0, 1.0, 1.0, 0.0, 0.0]);
        // the per-example count agrees with the mask
        assert_eq!((a.n_targets(), b.n_targets()), (2, 1));
        assert_eq!(a.n_targets() + b.n_targets(), bt.n_targets());
    }
}
