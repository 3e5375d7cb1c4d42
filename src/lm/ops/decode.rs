//! Decoding kernels for a few rows (m ≤ [`SMALL_ROWS`]): the weight's
//! rows split over the pool in fixed blocks, so sums are deterministic.

use candle_core::{CpuStorage, Layout, Shape, Tensor};
use rayon::prelude::*;

use crate::nn::ops::contiguous;

/// Rows at most this many take the decoding kernels
/// ([`linear_small`](super::linear_small), [`matmul_nt_small`]); more go
/// to candle's matmul.
pub const SMALL_ROWS: usize = 4;

/// Output columns per task of the decoding head.
const COL_BLOCK: usize = 256;
/// Weight rows per task of [`linear_small`](super::linear_small).
const ROW_BLOCK: usize = 128;

/// `b + x·W` for a few rows (see [`linear_small`](super::linear_small)):
/// the weight's rows in fixed blocks over the pool, the partial sums added
/// in block order.
pub(super) fn few_rows_onto_bias(
    x: &[f32],
    w: &[f32],
    b: &[f32],
    m: usize,
    k: usize,
    n: usize,
) -> Vec<f32> {
    // Each task takes a fixed block of W's rows (contiguous memory,
    // streamed once) and returns its partial y; the partials are added
    // in block order, so the sums do not depend on the thread count.
    let partials: Vec<Vec<f32>> = (0..k.div_ceil(ROW_BLOCK))
        .into_par_iter()
        .map(|blk| {
            let (i0, i1) = (blk * ROW_BLOCK, ((blk + 1) * ROW_BLOCK).min(k));
            let mut acc = vec![0f32; m * n];
            // compiled for the widest vector unit the CPU has (the sums
            // are the same: each output lane adds in row order)
            pulp::Arch::new().dispatch(|| {
                // four weight rows per pass (four read streams, one
                // store of the sums); the additions stay in row order
                let mut i = i0;
                while i + 4 <= i1 {
                    let row = |d: usize| &w[(i + d) * n..(i + d + 1) * n];
                    let (w0, w1, w2, w3) = (row(0), row(1), row(2), row(3));
                    for r in 0..m {
                        let a = &x[r * k + i..r * k + i + 4];
                        let o = &mut acc[r * n..(r + 1) * n];
                        let (w0, w1, w2, w3) = (
                            &w0[..o.len()],
                            &w1[..o.len()],
                            &w2[..o.len()],
                            &w3[..o.len()],
                        );
                        for j in 0..o.len() {
                            o[j] = o[j] + a[0] * w0[j] + a[1] * w1[j] + a[2] * w2[j] + a[3] * w3[j];
                        }
                    }
                    i += 4;
                }
                for i in i..i1 {
                    let wr = &w[i * n..(i + 1) * n];
                    for r in 0..m {
                        let a = x[r * k + i];
                        for (o, &wv) in acc[r * n..(r + 1) * n].iter_mut().zip(wr) {
                            *o += a * wv;
                        }
                    }
                }
            });
            acc
        })
        .collect();
    let mut y: Vec<f32> = (0..m).flat_map(|_| b.iter().copied()).collect();
    for p in &partials {
        for (o, &v) in y.iter_mut().zip(p) {
            *o += v;
        }
    }
    y
}

/// `x·Wᵀ` for a few rows: `x` `[m, k]` (m ≤ [`SMALL_ROWS`]), `W` `[n, k]`
/// row-major (the tied LM head: one dot product per vocabulary row), the
/// rows split over the pool. Deterministic and differentiable like
/// [`linear_small`](super::linear_small).
pub fn matmul_nt_small(x: &Tensor, w: &Tensor) -> candle_core::Result<Tensor> {
    x.contiguous()?.apply_op2(&w.contiguous()?, MatmulNtSmall)
}

struct MatmulNtSmall;

/// Dot product in 16 lanes (vectorizes without reassociating floats
/// differently from run to run).
#[inline(always)]
pub(super) fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; 16];
    let (ac, bc) = (a.chunks_exact(16), b.chunks_exact(16));
    let (ar, br) = (ac.remainder(), bc.remainder());
    for (x, y) in ac.zip(bc) {
        for l in 0..16 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for (x, y) in ar.iter().zip(br) {
        s += x * y;
    }
    s
}

impl candle_core::CustomOp2 for MatmulNtSmall {
    fn name(&self) -> &'static str {
        "corplex-matmul-nt-small"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = contiguous::<f32>(s1, l1, "head")?;
        let w = contiguous::<f32>(s2, l2, "head")?;
        let (m, k) = l1.shape().dims2()?;
        let (n, k2) = l2.shape().dims2()?;
        if k != k2 || m > SMALL_ROWS {
            candle_core::bail!("corplex head: [{m}, {k}]·[{n}, {k2}]ᵀ")
        }
        // column-major result, transposed at the end: task per row block
        let mut yt = vec![0f32; n * m];
        yt.par_chunks_mut(COL_BLOCK * m)
            .zip(w.par_chunks(COL_BLOCK * k))
            .for_each(|(out, rows)| {
                pulp::Arch::new().dispatch(|| {
                    for (o, wr) in out.chunks_mut(m).zip(rows.chunks(k)) {
                        for (r, o) in o.iter_mut().enumerate() {
                            *o = dot(&x[r * k..(r + 1) * k], wr);
                        }
                    }
                })
            });
        let mut y = vec![0f32; m * n];
        for j in 0..n {
            for r in 0..m {
                y[r * n + j] = yt[j * m + r];
            }
        }
        Ok((CpuStorage::F32(y), Shape::from((m, n))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        Ok((Some(grad.matmul(w)?), Some(grad.t()?.matmul(x)?)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lm::ops::linear_small;
    use crate::nn::ops::max_abs_diff;
    use candle_core::{Device, Var};

    fn rand(shape: (usize, usize), seed: u64) -> Tensor {
        let n = shape.0 * shape.1;
        let v: Vec<f32> = (0..n)
            .map(|i| (((i as u64 * 2654435761 + seed * 97) % 1000) as f32 / 500.0) - 1.0)
            .collect();
        Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
    }

    #[test]
    fn small_kernels_match_matmul() {
        for m in 1..=SMALL_ROWS {
            let (x, w, b) = (rand((m, 70), 1), rand((70, 600), 2), rand((1, 600), 3));
            let want = x.matmul(&w).unwrap().broadcast_add(&b).unwrap();
            let got = linear_small(&x, &w, &b.flatten_all().unwrap()).unwrap();
            assert!(max_abs_diff(&want, &got).unwrap() < 1e-4);
            let wt = rand((530, 70), 4);
            let want = x.matmul(&wt.t().unwrap()).unwrap();
            let got = matmul_nt_small(&x, &wt).unwrap();
            assert!(max_abs_diff(&want, &got).unwrap() < 1e-4);
        }
    }

    #[test]
    fn linear_small_backward_matches() {
        let x = Var::from_tensor(&rand((2, 9), 5)).unwrap();
        let w = Var::from_tensor(&rand((9, 300), 6)).unwrap();
        let b = Var::from_tensor(&rand((1, 300), 7).flatten_all().unwrap()).unwrap();
        let wt = Var::from_tensor(&rand((300, 9), 8)).unwrap();
        let h = matmul_nt_small(x.as_tensor(), wt.as_tensor()).unwrap();
        let hc = x.as_tensor().matmul(&wt.as_tensor().t().unwrap()).unwrap();
        let (gh, ghc) = (
            h.sqr().unwrap().sum_all().unwrap().backward().unwrap(),
            hc.sqr().unwrap().sum_all().unwrap().backward().unwrap(),
        );
        for v in [&x, &wt] {
            let d = max_abs_diff(
                gh.get(v.as_tensor()).unwrap(),
                ghc.get(v.as_tensor()).unwrap(),
            );
            assert!(d.unwrap() < 1e-3);
        }
        let a = linear_small(x.as_tensor(), w.as_tensor(), b.as_tensor()).unwrap();
        let c = x
            .as_tensor()
            .matmul(w.as_tensor())
            .unwrap()
            .broadcast_add(b.as_tensor())
            .unwrap();
        let (ga, gc) = (
            a.sqr().unwrap().sum_all().unwrap().backward().unwrap(),
            c.sqr().unwrap().sum_all().unwrap().backward().unwrap(),
        );
        for v in [&x, &w, &b] {
            let d = max_abs_diff(
                ga.get(v.as_tensor()).unwrap(),
                gc.get(v.as_tensor()).unwrap(),
            );
            assert!(d.unwrap() < 1e-3);
        }
    }
}
