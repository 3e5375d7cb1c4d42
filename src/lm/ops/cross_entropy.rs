//! Cross-entropy of logit rows, and of the tied LM head without
//! materialising the logits' gradient, fused on CPU f32.

use candle_core::{CpuStorage, Layout, Shape, Tensor, D};
use rayon::prelude::*;

use super::activation::fast_exp_neg;
use super::grad_sink;
use super::linear::at_b_into;
use crate::nn::ops::{contiguous, contiguous_mut, with_cpu_f32};

struct CrossEntropy;

impl candle_core::CustomOp2 for CrossEntropy {
    fn name(&self) -> &'static str {
        "corplex-cross-entropy"
    }

    /// Per row: logsumexp(logits) − logits[target].
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = contiguous::<f32>(s1, l1, "cross entropy")?;
        let t = contiguous::<u32>(s2, l2, "cross entropy")?;
        let (n, v) = l1.shape().dims2()?;
        if t.len() != n {
            candle_core::bail!("corplex cross entropy: {n} rows but {} targets", t.len())
        }
        if let Some(&bad) = t.iter().find(|&&tg| tg as usize >= v) {
            candle_core::bail!("corplex cross entropy: target {bad} ≥ vocabulary {v}")
        }
        let mut out = Vec::with_capacity(n);
        x.par_chunks(v)
            .zip(t.par_iter())
            .map(|(row, &tg)| pulp::Arch::new().dispatch(RowLse(row)) - row[tg as usize])
            .collect_into_vec(&mut out);
        Ok((CpuStorage::F32(out), Shape::from(n)))
    }

    fn bwd(
        &self,
        logits: &Tensor,
        targets: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let g = logits.detach().copy()?;
        ce_grad_over(&g, &targets.contiguous()?, res, grad)?;
        Ok((Some(g), None))
    }
}

/// `row ← exp(row − lse) · gr` under the best SIMD level (see [`RowLse`]).
struct ExpScale<'a> {
    row: &'a mut [f32],
    lse: f32,
    gr: f32,
}

impl pulp::WithSimd for ExpScale<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let (lse, gr) = (self.lse, self.gr);
        for z in self.row.iter_mut() {
            *z = fast_exp_neg(*z - lse) * gr;
        }
    }
}

/// log Σ exp of one row, run under the best SIMD level: the `with_simd`
/// body is inlined into pulp's target-feature function (a closure passed
/// to `dispatch` need not be, and then runs on SSE2). Lane-wise max and sum
/// so both loops vectorize (`f32::max` folds do not).
struct RowLse<'a>(&'a [f32]);

impl pulp::WithSimd for RowLse<'_> {
    type Output = f32;

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> f32 {
        const L: usize = 16;
        let row = self.0;
        let chunks = row.chunks_exact(L);
        let rest = chunks.remainder();
        let mut m = [f32::NEG_INFINITY; L];
        for c in row.chunks_exact(L) {
            for l in 0..L {
                m[l] = if c[l] > m[l] { c[l] } else { m[l] };
            }
        }
        let mut max = f32::NEG_INFINITY;
        for &z in m.iter().chain(rest) {
            if z > max {
                max = z;
            }
        }
        let mut acc = [0f32; L];
        for c in chunks {
            for l in 0..L {
                acc[l] += fast_exp_neg(c[l] - max);
            }
        }
        let rest: f32 = rest.iter().map(|&z| fast_exp_neg(z - max)).sum();
        max + (acc.iter().sum::<f32>() + rest).ln()
    }
}

/// Cross-entropy of each row of `logits` `[N, V]` against `targets` `[N]`
/// (u32), differentiable in the logits; fused on CPU f32.
pub fn cross_entropy_rows(logits: &Tensor, targets: &Tensor) -> candle_core::Result<Tensor> {
    if logits.device().is_cpu() && logits.dtype() == candle_core::DType::F32 {
        logits
            .contiguous()?
            .apply_op2(&targets.contiguous()?, CrossEntropy)
    } else {
        let lsm = candle_nn::ops::log_softmax(logits, D::Minus1)?;
        lsm.gather(&targets.unsqueeze(1)?, 1)?.squeeze(1)?.neg()
    }
}

/// Cross-entropy of the tied LM head: per row of `h` `[N, k]` (final
/// hidden states), `logsumexp(h·Wᵀ) − (h·Wᵀ)[target]` with `W` `[V, k]`
/// (fused on CPU f32, composed elsewhere), differentiable in `h` and `W`.
///
/// The logits are computed outside the autograd graph and kept by the op;
/// the backward turns them into their gradient in place and multiplies
/// out `dh = G·W` and `dW = Gᵀ·h`. Through candle's graph the `[N, V]`
/// logits gradient would be allocated, zero-filled and accumulated by an
/// addition — three extra passes over the largest tensor of a step.
pub fn head_cross_entropy(h: &Tensor, w: &Tensor, targets: &Tensor) -> candle_core::Result<Tensor> {
    if !h.device().is_cpu() || h.dtype() != candle_core::DType::F32 {
        return cross_entropy_rows(&h.matmul(&w.t()?)?, targets);
    }
    let logits = h.detach().matmul(&w.detach().t()?)?;
    let targets = targets.contiguous()?;
    let loss = logits.apply_op2_no_bwd(&targets, &CrossEntropy)?;
    h.apply_op3(w, &loss.detach(), HeadCrossEntropy { logits, targets })
}

/// See [`head_cross_entropy`]: the forward hands back the loss computed
/// beside it; the backward owns the logits.
struct HeadCrossEntropy {
    logits: Tensor,
    targets: Tensor,
}

impl candle_core::CustomOp3 for HeadCrossEntropy {
    fn name(&self) -> &'static str {
        "corplex-head-cross-entropy"
    }

    fn cpu_fwd(
        &self,
        _s1: &CpuStorage,
        _l1: &Layout,
        _s2: &CpuStorage,
        _l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let loss = contiguous::<f32>(s3, l3, "head cross entropy")?;
        Ok((CpuStorage::F32(loss.to_vec()), l3.shape().clone()))
    }

    fn bwd(
        &self,
        h: &Tensor,
        w: &Tensor,
        loss: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        ce_grad_over(&self.logits, &self.targets, loss, grad)?;
        let g = &self.logits;
        let dh = g.matmul(w)?;
        if grad_sink::active() {
            let (n, v) = g.dims2()?;
            let k = h.dim(1)?;
            with_cpu_f32(g, "head grad", |gs| {
                with_cpu_f32(h, "head grad", |hs| {
                    grad_sink::accumulate(w, |buf| at_b_into(buf, gs, hs, n, v, k))
                })
            })?;
            return Ok((Some(dh), None, None));
        }
        let dw = g.t()?.matmul(h)?;
        Ok((Some(dh), Some(dw), None))
    }
}

/// Turn `logits` (contiguous, owned by the caller) into the cross-entropy
/// gradient, given each row's `loss` and incoming `grad`.
fn ce_grad_over(
    logits: &Tensor,
    targets: &Tensor,
    loss: &Tensor,
    grad: &Tensor,
) -> candle_core::Result<()> {
    // the loss and its gradient, per row, side by side: [N, 2]
    let lg = Tensor::stack(&[loss, &grad.contiguous()?], 1)?;
    logits.inplace_op3(targets, &lg, &CrossEntropyGradInPlace)
}

/// The cross-entropy gradient `(softmax(row) − onehot(target)) · grad[row]`
/// written over the logits themselves, with the row's log-sum-exp recovered
/// from its loss (`lse = loss + z[target]`): one exp per element.
struct CrossEntropyGradInPlace;

impl candle_core::InplaceOp3 for CrossEntropyGradInPlace {
    fn name(&self) -> &'static str {
        "corplex-cross-entropy-grad-inplace"
    }

    fn cpu_fwd(
        &self,
        s1: &mut CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<()> {
        let (n, v) = l1.shape().dims2()?;
        let x = contiguous_mut(s1, l1, "cross entropy grad")?;
        let t = contiguous::<u32>(s2, l2, "cross entropy grad")?;
        let lg = contiguous::<f32>(s3, l3, "cross entropy grad")?;
        if t.len() != n || lg.len() != 2 * n {
            candle_core::bail!("corplex cross entropy grad: shapes differ")
        }
        x.par_chunks_mut(v).enumerate().for_each(|(r, row)| {
            let tg = t[r] as usize;
            let (loss, gr) = (lg[2 * r], lg[2 * r + 1]);
            let lse = loss + row[tg];
            let zt = row[tg];
            pulp::Arch::new().dispatch(ExpScale { row, lse, gr });
            row[tg] = (fast_exp_neg(zt - lse) - 1.0) * gr;
        });
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::ops::max_abs_diff;
    use candle_core::{Device, Var};

    #[test]
    fn cross_entropy_matches_log_softmax_and_its_gradient() {
        let dev = Device::Cpu;
        let x = Var::from_tensor(
            &Tensor::new(
                &[[1f32, -2.0, 0.5], [3.0, 3.0, -1.0], [0.0, 0.1, 0.2]],
                &dev,
            )
            .unwrap(),
        )
        .unwrap();
        let t = Tensor::new(&[2u32, 0, 1], &dev).unwrap();
        let w = Tensor::new(&[1f32, 0.0, 2.0], &dev).unwrap();
        let a = cross_entropy_rows(x.as_tensor(), &t).unwrap();
        let lsm = candle_nn::ops::log_softmax(x.as_tensor(), D::Minus1).unwrap();
        let b = lsm
            .gather(&t.unsqueeze(1).unwrap(), 1)
            .unwrap()
            .squeeze(1)
            .unwrap()
            .neg()
            .unwrap();
        assert!(max_abs_diff(&a, &b).unwrap() < 1e-6);
        let ga = (&a * &w).unwrap().sum_all().unwrap().backward().unwrap();
        let gb = (&b * &w).unwrap().sum_all().unwrap().backward().unwrap();
        let d = max_abs_diff(
            ga.get(x.as_tensor()).unwrap(),
            gb.get(x.as_tensor()).unwrap(),
        )
        .unwrap();
        assert!(d < 1e-6, "{d}");
    }
}
