//! Softmax over the last dimension and the scaled causal softmax of
//! attention, fused on CPU f32 with their backward passes.
//!
//! candle's own fused softmax has no backward; the composed one allocates
//! five full-size tensors. [`softmax_last_dim`] is one pass forward and
//! three tensor ops backward.

use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor, D};
use rayon::prelude::*;

use crate::nn::ops::contiguous;

/// `d = softmax(scale · s)` of one row.
#[inline]
fn softmax_row(d: &mut [f32], s: &[f32], scale: f32) {
    let max = s.iter().copied().fold(f32::NEG_INFINITY, f32::max) * scale;
    let mut sum = 0f32;
    for (d, &x) in d.iter_mut().zip(s) {
        let e = (x * scale - max).exp();
        *d = e;
        sum += e;
    }
    let inv = 1.0 / sum;
    d.iter_mut().for_each(|x| *x *= inv);
}

/// Softmax's backward over the last dimension: `s ⊙ (g − Σ g⊙s)`.
fn softmax_grad(res: &Tensor, grad: &Tensor) -> candle_core::Result<Tensor> {
    let gs = (grad * res)?;
    let sum = gs.sum_keepdim(D::Minus1)?;
    gs - res.broadcast_mul(&sum)?
}

struct Softmax;

impl CustomOp1 for Softmax {
    fn name(&self) -> &'static str {
        "corplex-softmax"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let src = contiguous::<f32>(storage, layout, "softmax")?;
        let dims = layout.shape().dims();
        let n = dims[dims.len() - 1];
        let mut dst = vec![0f32; src.len()];
        dst.par_chunks_mut(n)
            .zip(src.par_chunks(n))
            .with_min_len(64)
            .for_each(|(d, s)| softmax_row(d, s, 1.0));
        Ok((CpuStorage::F32(dst), Shape::from_dims(dims)))
    }

    fn bwd(
        &self,
        _arg: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(softmax_grad(res, grad)?))
    }
}

/// Scaled causal softmax over the last dimension of attention scores
/// `[.., T, T_total]`: query row `i` sees keys `0 ..= T_total − T + i`;
/// the rest get probability 0. Fuses the scale, the mask and the softmax
/// (forward one pass; backward three tensor ops).
pub fn causal_softmax(att: &Tensor, scale: f64) -> candle_core::Result<Tensor> {
    let dims = att.dims();
    if dims.len() < 2 || dims[dims.len() - 1] < dims[dims.len() - 2] {
        candle_core::bail!("causal softmax needs [.., T, T_total] with T_total ≥ T, got {dims:?}")
    }
    if att.device().is_cpu() && att.dtype() == candle_core::DType::F32 {
        return att.contiguous()?.apply_op1(CausalSoftmax {
            scale: scale as f32,
        });
    }
    let (t, total) = (dims[dims.len() - 2], dims[dims.len() - 1]);
    let mask = causal_mask(t, total, att.device())?.to_dtype(att.dtype())?;
    candle_nn::ops::softmax(&(att * scale)?.broadcast_add(&mask)?, D::Minus1)
}

/// The additive causal mask `[t, total]` (0 or −∞): query `i` sees keys
/// `0 ..= total − t + i`.
pub fn causal_mask(
    t: usize,
    total: usize,
    dev: &candle_core::Device,
) -> candle_core::Result<Tensor> {
    let past = total - t;
    let m: Vec<f32> = (0..t)
        .flat_map(|i| (0..total).map(move |j| if j > past + i { f32::NEG_INFINITY } else { 0.0 }))
        .collect();
    Tensor::from_vec(m, (t, total), dev)
}

struct CausalSoftmax {
    scale: f32,
}

impl CustomOp1 for CausalSoftmax {
    fn name(&self) -> &'static str {
        "corplex-causal-softmax"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let src = contiguous::<f32>(storage, layout, "causal softmax")?;
        let dims = layout.shape().dims();
        let (t, n) = (dims[dims.len() - 2], dims[dims.len() - 1]);
        let past = n - t;
        let scale = self.scale;
        let mut dst = vec![0f32; src.len()];
        dst.par_chunks_mut(n)
            .zip(src.par_chunks(n))
            .enumerate()
            .with_min_len(64)
            .for_each(|(r, (d, s))| {
                let valid = past + r % t + 1;
                softmax_row(&mut d[..valid], &s[..valid], scale);
            });
        Ok((CpuStorage::F32(dst), Shape::from_dims(dims)))
    }

    fn bwd(
        &self,
        _arg: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        // Masked entries have s = 0, so their gradient is 0.
        Ok(Some((softmax_grad(res, grad)? * self.scale as f64)?))
    }
}

/// Softmax over the last dimension, differentiable (f32 on CPU; other
/// devices and dtypes use candle's composed softmax).
pub fn softmax_last_dim(x: &Tensor) -> candle_core::Result<Tensor> {
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
        x.contiguous()?.apply_op1(Softmax)
    } else {
        candle_nn::ops::softmax(x, D::Minus1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::ops::max_abs_diff;
    use crate::nn::ops::tests::assert_same_gradients;
    use candle_core::{Device, Var};

    #[test]
    fn matches_the_composed_softmax_and_its_gradient() {
        let dev = Device::Cpu;
        let x = Var::from_tensor(
            &Tensor::new(
                &[[1f32, -2.0, 0.5, f32::NEG_INFINITY], [3.0, 3.0, -1.0, 0.0]],
                &dev,
            )
            .unwrap(),
        )
        .unwrap();
        let w = Tensor::new(&[[0.3f32, -1.0, 2.0, 0.7], [1.0, 0.1, -0.4, 0.2]], &dev).unwrap();
        let a = softmax_last_dim(x.as_tensor()).unwrap();
        let b = candle_nn::ops::softmax(x.as_tensor(), D::Minus1).unwrap();
        let ga = (&a * &w).unwrap().sum_all().unwrap().backward().unwrap();
        let gb = (&b * &w).unwrap().sum_all().unwrap().backward().unwrap();
        let d = |p: &Tensor, q: &Tensor| max_abs_diff(p, q).unwrap();
        assert!(d(&a, &b) < 1e-6);
        assert!(
            d(
                ga.get(x.as_tensor()).unwrap(),
                gb.get(x.as_tensor()).unwrap()
            ) < 1e-6
        );
    }

    #[test]
    fn causal_softmax_matches_scale_mask_softmax_and_its_gradient() {
        let dev = Device::Cpu;
        // [B=2, H=1, T=3, T_total=5]: two cached positions.
        let data: Vec<f32> = (0..30)
            .map(|i| ((i * 13 % 11) as f32 - 5.0) * 0.7)
            .collect();
        let x = Var::from_tensor(&Tensor::from_vec(data, (2, 1, 3, 5), &dev).unwrap()).unwrap();
        let coef = Tensor::from_vec(
            (0..30).map(|i| (i % 4) as f32 - 1.5).collect::<Vec<_>>(),
            (2, 1, 3, 5),
            &dev,
        )
        .unwrap();
        let fused = causal_softmax(x.as_tensor(), 0.5).unwrap();
        let mask = causal_mask(3, 5, &dev).unwrap();
        assert_eq!(mask.to_vec2::<f32>().unwrap()[0][3], f32::NEG_INFINITY);
        assert_eq!(mask.to_vec2::<f32>().unwrap()[0][2], 0.0);
        let composed = candle_nn::ops::softmax(
            &(x.as_tensor() * 0.5).unwrap().broadcast_add(&mask).unwrap(),
            D::Minus1,
        )
        .unwrap();
        assert!(max_abs_diff(&fused, &composed).unwrap() < 1e-6);
        assert_same_gradients(&fused, &composed, &coef, &[&x], 1e-5);
    }
}
