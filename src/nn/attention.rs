//! BERT self-attention for inference on CPU f32, fused and without
//! padding: the real pieces of a batch are packed into `[R, H]` rows, and
//! for every sentence, head and piece `softmax(q·kᵀ/√d)·v` over the
//! sentence's pieces is one pass. It reads q and v in those rows and the
//! keys from one copy per sentence transposed by head (no head split,
//! score tensor or padded key), and writes each head's output into its
//! columns of the `[R, H]` result.
//!
//! The composed candle ops (`bert.rs`) stay for training: this kernel has
//! no backward pass, and callers use it only on tensors that track no
//! gradient.

use candle_core::Tensor;
use rayon::prelude::*;

use super::ops::{exp_neg, with_cpu_f32};

/// Query rows per parallel work unit.
const QUERY_ROWS: usize = 16;

/// Self-attention of `heads` heads over packed `q`, `k` and `v` `[R, H]`
/// (CPU f32), where sentence `s` is rows `spans[s].0 .. spans[s].0 +
/// spans[s].1` (in order, together covering all `R` rows): row `i` of the
/// result `[R, H]` holds, for each head `h`, `Σ_j softmax_j(q_{h,i}·k_{h,j}
/// /√d)·v_{h,j}` over the rows `j` of its sentence, `d = H / heads`.
pub fn self_attention(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    spans: &[(usize, usize)],
    heads: usize,
) -> candle_core::Result<Tensor> {
    let (r, h) = q.dims2()?;
    if k.dims() != q.dims() || v.dims() != q.dims() {
        candle_core::bail!(
            "corplex attention: q {:?}, k {:?}, v {:?}",
            q.dims(),
            k.dims(),
            v.dims()
        )
    }
    if h == 0 || heads == 0 || !h.is_multiple_of(heads) {
        candle_core::bail!("corplex attention: {heads} heads for width {h}")
    }
    let mut at = 0;
    for &(start, len) in spans {
        if start != at {
            candle_core::bail!("corplex attention: a span starts at row {start}, expected {at}")
        }
        at += len;
    }
    if at != r {
        candle_core::bail!("corplex attention: spans cover {at} of {r} rows")
    }
    let mut out = vec![0f32; r * h];
    // one mutable block of rows per sentence
    let mut blocks: Vec<(usize, &mut [f32])> = Vec::with_capacity(spans.len());
    let mut rest = out.as_mut_slice();
    for &(start, len) in spans {
        let (block, tail) = rest.split_at_mut(len * h);
        blocks.push((start, block));
        rest = tail;
    }
    with_cpu_f32(q, "attention", |qs| {
        with_cpu_f32(k, "attention", |ks| {
            with_cpu_f32(v, "attention", |vs| {
                blocks.into_par_iter().for_each(|(start, o)| {
                    let rows = start * h..start * h + o.len();
                    let sent = Sentence {
                        q: &qs[rows.clone()],
                        k_t: &keys_by_head(&ks[rows.clone()], h),
                        v: &vs[rows],
                        width: h,
                        heads,
                    };
                    o.par_chunks_mut(QUERY_ROWS * h)
                        .enumerate()
                        .for_each(|(c, rows)| sent.rows(c * QUERY_ROWS, rows));
                });
                Ok(())
            })
        })
    })?;
    Tensor::from_vec(out, (r, h), q.device())
}

/// A sentence's keys `k` `[n, H]` by head, transposed: `[heads·d, n]`, so
/// that one query's scores against all keys are sums of contiguous rows
/// (`h` > 0: [`self_attention`] checks it).
fn keys_by_head(k: &[f32], h: usize) -> Vec<f32> {
    let n = k.len() / h;
    let mut out = vec![0f32; h * n];
    for (j, row) in k.chunks_exact(h).enumerate() {
        // column c of a row is dimension c % d of head c / d: row c of
        // the result
        for (c, &x) in row.iter().enumerate() {
            out[c * n + j] = x;
        }
    }
    out
}

/// One sentence's q and v rows `[n, H]` and its keys by head
/// ([`keys_by_head`]).
struct Sentence<'a> {
    q: &'a [f32],
    k_t: &'a [f32],
    v: &'a [f32],
    width: usize,
    heads: usize,
}

impl Sentence<'_> {
    /// The output rows `first..` (as many as `out` holds, `[r, H]`).
    fn rows(&self, first: usize, out: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has the features the function is compiled for.
            return unsafe { self.rows_avx2(first, out) };
        }
        self.rows_generic(first, out)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn rows_avx2(&self, first: usize, out: &mut [f32]) {
        self.rows_generic(first, out)
    }

    #[inline(always)]
    fn rows_generic(&self, first: usize, out: &mut [f32]) {
        let h = self.width;
        let d = h / self.heads;
        let n = self.q.len() / h;
        let scale = 1.0 / (d as f32).sqrt();
        let mut p = vec![0f32; n];
        for (i, y_row) in (first..).zip(out.chunks_exact_mut(h)) {
            for head in 0..self.heads {
                let o = head * d;
                let qi = &self.q[i * h + o..i * h + o + d];
                // p = q·kᵀ over all keys at once: Σ_c q_c · (row c of kᵀ)
                p.fill(0.0);
                for (c, &qc) in qi.iter().enumerate() {
                    let row = &self.k_t[(o + c) * n..(o + c + 1) * n];
                    for (pj, &kj) in p.iter_mut().zip(row) {
                        *pj += qc * kj;
                    }
                }
                let max = lanes_max(&p) * scale;
                for pj in p.iter_mut() {
                    *pj = exp_neg(*pj * scale - max);
                }
                let sum = lanes_sum(&p);
                let y = &mut y_row[o..o + d];
                for (j, &pj) in p.iter().enumerate() {
                    for (y, &vv) in y.iter_mut().zip(&self.v[j * h + o..j * h + o + d]) {
                        *y += pj * vv;
                    }
                }
                let inv = 1.0 / sum;
                for y in y.iter_mut() {
                    *y *= inv;
                }
            }
        }
    }
}

/// `Σ a`, in eight lanes (so that it vectorizes) and then across.
#[inline(always)]
fn lanes_sum(a: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    let mut chunks = a.chunks_exact(8);
    for c in &mut chunks {
        for l in 0..8 {
            acc[l] += c[l];
        }
    }
    acc.iter().sum::<f32>() + chunks.remainder().iter().sum::<f32>()
}

/// `max a` (−∞ for none), in eight lanes and then across.
#[inline(always)]
fn lanes_max(a: &[f32]) -> f32 {
    let mut acc = [f32::NEG_INFINITY; 8];
    let mut chunks = a.chunks_exact(8);
    for c in &mut chunks {
        for l in 0..8 {
            acc[l] = acc[l].max(c[l]);
        }
    }
    let rest = chunks
        .remainder()
        .iter()
        .fold(f32::NEG_INFINITY, |m, &x| m.max(x));
    acc.iter().fold(rest, |m, &x| m.max(x))
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    /// The composed candle ops of `bert.rs`, as training runs them.
    fn composed(q: &Tensor, k: &Tensor, v: &Tensor, keep: &[u32], heads: usize) -> Tensor {
        let (b, t, _) = q.dims3().unwrap();
        let mask = Tensor::from_vec(keep.to_vec(), (b, t), &Device::Cpu).unwrap();
        let bias = crate::nn::bert::padding_bias(&mask, candle_core::DType::F32).unwrap();
        crate::nn::bert::composed_attention(q, k, v, &bias, heads).unwrap()
    }

    #[test]
    fn packed_attention_matches_the_composed_ops_on_real_rows() {
        let dev = Device::Cpu;
        // three sentences of 37 slots (past two query blocks), width 24 =
        // 3 heads of 8; 37, 5 and 1 real pieces
        let (b, t, h, heads) = (3, 37, 24, 3);
        let r = |s: u64| {
            let mut x = s;
            let v: Vec<f32> = (0..b * t * h)
                .map(|_| {
                    x = x
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    ((x >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 4.0
                })
                .collect();
            Tensor::from_vec(v, (b, t, h), &dev).unwrap()
        };
        let (q, k, v) = (r(1), r(2), r(3));
        let lens = [37, 5, 1];
        let keep: Vec<u32> = (0..b * t).map(|i| (i % t < lens[i / t]) as u32).collect();
        let want = composed(&q, &k, &v, &keep, heads);
        // the real rows packed, sentence after sentence
        let real: Vec<u32> = (0..(b * t) as u32)
            .filter(|&i| keep[i as usize] != 0)
            .collect();
        let pack =
            |x: &Tensor| crate::nn::ops::gather_rows(&x.flatten_to(1).unwrap(), &real).unwrap();
        let (q, k, v) = (pack(&q), pack(&k), pack(&v));
        let spans = [(0, 37), (37, 5), (42, 1)];
        let fused = self_attention(&q, &k, &v, &spans, heads).unwrap();
        let (f, w) = (
            fused.to_vec2::<f32>().unwrap(),
            want.flatten_to(1).unwrap().to_vec2::<f32>().unwrap(),
        );
        let mut worst = 0f32;
        for (row, &i) in f.iter().zip(&real) {
            for (x, y) in row.iter().zip(&w[i as usize]) {
                worst = worst.max((x - y).abs());
            }
        }
        assert_eq!(f.len(), 43);
        assert!(worst < 1e-5, "largest difference {worst}");
        // a wrong head count or shape is an error, not a panic
        assert!(self_attention(&q, &k, &v, &spans, 5).is_err());
        assert!(self_attention(&q, &k, &v, &spans[1..], heads).is_err());
        assert!(self_attention(&q, &k, &v, &[(0, 37), (38, 5)], heads).is_err());
    }
}
