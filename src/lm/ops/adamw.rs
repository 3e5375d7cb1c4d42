//! The AdamW step in place (three element-wise passes) and the sum of
//! squares behind gradient-norm clipping.

use candle_core::{CpuStorage, Layout, Tensor};
use rayon::prelude::*;

use super::decode::dot;
use crate::nn::ops::{contiguous, contiguous_mut};

/// AdamW's hyperparameters for one step of one tensor (PyTorch's
/// `torch.optim.AdamW` arithmetic).
#[derive(Debug, Clone, Copy)]
pub struct AdamHyper {
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Denominator epsilon.
    pub eps: f64,
    /// Learning rate.
    pub lr: f64,
    /// Decoupled weight decay of this tensor (0 for biases and norms).
    pub decay: f64,
    /// `1 − β₁ᵗ`.
    pub bc1: f64,
    /// `1 − β₂ᵗ`.
    pub bc2: f64,
    /// Factor applied to the gradient first (clipping).
    pub grad_scale: f64,
}

/// Elements per task of the element-wise kernels.
const ELEM_BLOCK: usize = 1 << 14;

/// One AdamW step of `p` in place, its moments `m` and `v` updated in place
/// too, from gradient `g` (CPU, f32, all the same shape): three
/// element-wise passes (each moment, then the parameter) instead of a dozen
/// temporary tensors of the parameter's size. Deterministic.
pub fn adamw_update(
    p: &Tensor,
    m: &Tensor,
    v: &Tensor,
    g: &Tensor,
    h: &AdamHyper,
) -> candle_core::Result<()> {
    let g = g.contiguous()?;
    m.inplace_op2(
        &g,
        &AdamMoment {
            h: *h,
            second: false,
        },
    )?;
    v.inplace_op2(
        &g,
        &AdamMoment {
            h: *h,
            second: true,
        },
    )?;
    p.inplace_op3(m, v, &AdamParam(*h))
}

/// `m ← β₁m + (1−β₁)·s·g` (the first moment) or, with `second`,
/// `v ← β₂v + (1−β₂)·(s·g)²`, in place.
struct AdamMoment {
    h: AdamHyper,
    second: bool,
}

impl candle_core::InplaceOp2 for AdamMoment {
    fn name(&self) -> &'static str {
        "corplex-adam-moment"
    }

    fn cpu_fwd(
        &self,
        s1: &mut CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<()> {
        let mv = contiguous_mut(s1, l1, "adam")?;
        let g = contiguous::<f32>(s2, l2, "adam")?;
        if g.len() != mv.len() {
            candle_core::bail!("corplex adam: shapes differ")
        }
        let beta = if self.second {
            self.h.beta2
        } else {
            self.h.beta1
        };
        let (keep, take, s) = (beta as f32, (1.0 - beta) as f32, self.h.grad_scale as f32);
        let second = self.second;
        mv.par_chunks_mut(ELEM_BLOCK)
            .zip(g.par_chunks(ELEM_BLOCK))
            .for_each(|(mv, g)| {
                for (x, &g) in mv.iter_mut().zip(g) {
                    let g = g * s;
                    *x = *x * keep + if second { g * g * take } else { g * take };
                }
            });
        Ok(())
    }
}

/// The parameter update from the new moments, in place.
struct AdamParam(AdamHyper);

impl candle_core::InplaceOp3 for AdamParam {
    fn name(&self) -> &'static str {
        "corplex-adam-param"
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
        let h = &self.0;
        let p = contiguous_mut(s1, l1, "adam")?;
        let m = contiguous::<f32>(s2, l2, "adam")?;
        let v = contiguous::<f32>(s3, l3, "adam")?;
        if m.len() != p.len() || v.len() != p.len() {
            candle_core::bail!("corplex adam: shapes differ")
        }
        let keep = (1.0 - h.lr * h.decay) as f32;
        let inv_sqrt_bc2 = (1.0 / h.bc2.sqrt()) as f32;
        let eps = h.eps as f32;
        let step = (h.lr / h.bc1) as f32;
        p.par_chunks_mut(ELEM_BLOCK)
            .zip(m.par_chunks(ELEM_BLOCK).zip(v.par_chunks(ELEM_BLOCK)))
            .for_each(|(p, (m, v))| {
                for ((p, &m), &v) in p.iter_mut().zip(m).zip(v) {
                    let denom = v.sqrt() * inv_sqrt_bc2 + eps;
                    *p = *p * keep - (m / denom) * step;
                }
            });
        Ok(())
    }
}

/// Sum of the squares of a tensor's elements, in f64 (gradient norms):
/// one read on CPU, summed in fixed blocks so the result does not depend
/// on the thread count.
pub fn sum_squares(t: &Tensor) -> candle_core::Result<f64> {
    if !t.device().is_cpu() || t.dtype() != candle_core::DType::F32 {
        return t
            .sqr()?
            .sum_all()?
            .to_dtype(candle_core::DType::F64)?
            .to_scalar::<f64>();
    }
    let t = t.contiguous()?;
    let (s, l) = t.storage_and_layout();
    let candle_core::Storage::Cpu(cs) = &*s else {
        candle_core::bail!("corplex sum of squares: not on the CPU")
    };
    let x = contiguous::<f32>(cs, l, "sum of squares")?;
    // f32 in 16 lanes within a block (vectorized), f64 across blocks
    let parts: Vec<f64> = x
        .par_chunks(ELEM_BLOCK)
        .map(|c| pulp::Arch::new().dispatch(|| dot(c, c) as f64))
        .collect();
    Ok(parts.iter().sum())
}
