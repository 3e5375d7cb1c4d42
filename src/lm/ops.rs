//! Fused CPU kernels with a backward pass, for training speed.
//!
//! candle's own fused softmax has no backward; the composed one allocates
//! five full-size tensors. [`softmax_last_dim`] is one pass forward and
//! three tensor ops backward.

use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor, D};
use rayon::prelude::*;

use crate::lm::grad_sink;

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

/// LayerNorm over the last dimension: `(x − mean) / √(var + eps) · w + b`
/// (population variance, as PyTorch). Fused on CPU f32: one pass forward,
/// one pass backward giving `dx`, `dw` and `db` together.
pub fn layer_norm(x: &Tensor, w: &Tensor, b: &Tensor, eps: f64) -> candle_core::Result<Tensor> {
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
        return x
            .contiguous()?
            .apply_op3(&w.contiguous()?, &b.contiguous()?, LayerNorm { eps });
    }
    let mean = x.mean_keepdim(D::Minus1)?;
    let xc = x.broadcast_sub(&mean)?;
    let var = xc.sqr()?.mean_keepdim(D::Minus1)?;
    xc.broadcast_div(&(var + eps)?.sqrt()?)?
        .broadcast_mul(w)?
        .broadcast_add(b)
}

/// Rows per parallel work unit of the LayerNorm kernels (fixed, so sums
/// are the same whatever the thread count).
const LN_ROWS: usize = 64;

/// Mean and 1/√(var + eps) of one row.
#[inline]
fn row_stats(x: &[f32], eps: f32) -> (f32, f32) {
    let n = x.len() as f32;
    let mean = x.iter().sum::<f32>() / n;
    let var = x.iter().map(|&v| (v - mean) * (v - mean)).sum::<f32>() / n;
    (mean, 1.0 / (var + eps).sqrt())
}

struct LayerNorm {
    eps: f64,
}

impl candle_core::CustomOp3 for LayerNorm {
    fn name(&self) -> &'static str {
        "corplex-layer-norm"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = contiguous::<f32>(s1, l1, "layer norm")?;
        let w = contiguous::<f32>(s2, l2, "layer norm")?;
        let b = contiguous::<f32>(s3, l3, "layer norm")?;
        let c = w.len();
        if c == 0 || x.len() % c != 0 || b.len() != c {
            candle_core::bail!("corplex layer norm: weight {c} does not divide input")
        }
        let eps = self.eps as f32;
        let mut y = vec![0f32; x.len()];
        y.par_chunks_mut(c * LN_ROWS)
            .zip(x.par_chunks(c * LN_ROWS))
            .for_each(|(y, x)| {
                for (y, x) in y.chunks_mut(c).zip(x.chunks(c)) {
                    let (mean, rstd) = row_stats(x, eps);
                    for i in 0..c {
                        y[i] = (x[i] - mean) * rstd * w[i] + b[i];
                    }
                }
            });
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let c = w.elem_count();
        let n = x.elem_count();
        let all = x.apply_op3_no_bwd(w, &grad.contiguous()?, &LayerNormGrad { eps: self.eps })?;
        let dx = all.narrow(0, 0, n)?.reshape(x.shape())?;
        let dw = all.narrow(0, n, c)?.reshape(w.shape())?;
        let db = all.narrow(0, n + c, c)?.reshape(w.shape())?;
        Ok((Some(dx), Some(dw), Some(db)))
    }
}

/// LayerNorm's backward: `[dx (flat), dw, db]` in one vector.
struct LayerNormGrad {
    eps: f64,
}

impl candle_core::CustomOp3 for LayerNormGrad {
    fn name(&self) -> &'static str {
        "corplex-layer-norm-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = contiguous::<f32>(s1, l1, "layer norm grad")?;
        let w = contiguous::<f32>(s2, l2, "layer norm grad")?;
        let g = contiguous::<f32>(s3, l3, "layer norm grad")?;
        let c = w.len();
        let n = x.len();
        let eps = self.eps as f32;
        let mut out = vec![0f32; n + 2 * c];
        let (dx, _) = out.split_at_mut(n);
        // Per work unit: dx rows, and partial dw/db, reduced in order below.
        let partials: Vec<Vec<f32>> = dx
            .par_chunks_mut(c * LN_ROWS)
            .zip(x.par_chunks(c * LN_ROWS).zip(g.par_chunks(c * LN_ROWS)))
            .map(|(dx, (x, g))| {
                let mut part = vec![0f32; 2 * c];
                let mut xhat = vec![0f32; c];
                for ((dx, x), g) in dx.chunks_mut(c).zip(x.chunks(c)).zip(g.chunks(c)) {
                    let (mean, rstd) = row_stats(x, eps);
                    let (mut s1, mut s2) = (0f32, 0f32);
                    for i in 0..c {
                        xhat[i] = (x[i] - mean) * rstd;
                        let gx = g[i] * w[i];
                        s1 += gx;
                        s2 += gx * xhat[i];
                        part[i] += g[i] * xhat[i];
                        part[c + i] += g[i];
                    }
                    let (m1, m2) = (s1 / c as f32, s2 / c as f32);
                    for i in 0..c {
                        dx[i] = rstd * (g[i] * w[i] - m1 - xhat[i] * m2);
                    }
                }
                part
            })
            .collect();
        let tail = &mut out[n..];
        for p in &partials {
            for (t, v) in tail.iter_mut().zip(p) {
                *t += v;
            }
        }
        Ok((CpuStorage::F32(out), Shape::from(n + 2 * c)))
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

/// Largest absolute difference between two tensors of one shape.
pub fn max_abs_diff(a: &Tensor, b: &Tensor) -> candle_core::Result<f32> {
    (a - b)?.abs()?.flatten_all()?.max(0)?.to_scalar::<f32>()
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
}

const SQRT_2_OVER_PI: f32 = 0.797_884_6;
const GELU_C: f32 = 0.044_715;

/// tanh as a rational function (Eigen's `ptanh_float`: degree-13/6 minimax
/// fit on [−7.9, 7.9], saturating outside). Branch-free, so the GELU loops
/// vectorise; within 5e-7 of `f32::tanh` (tested), where libm's `tanhf`
/// was the single costliest call of CPU training.
#[inline]
pub fn fast_tanh(x: f32) -> f32 {
    const CLAMP: f32 = 7.905_311;
    const A: [f32; 7] = [
        4.893_524_6e-3,
        6.372_619_3e-4,
        1.485_722_4e-5,
        5.122_297e-8,
        -8.604_672e-11,
        2.000_188e-13,
        -2.760_768_5e-16,
    ];
    const B: [f32; 4] = [4.893_525e-3, 2.268_434_6e-3, 1.185_347_1e-4, 1.198_258_4e-6];
    let x = x.clamp(-CLAMP, CLAMP);
    let x2 = x * x;
    let mut p = A[6];
    for &a in A[..6].iter().rev() {
        p = p * x2 + a;
    }
    let p = p * x;
    let q = ((B[3] * x2 + B[2]) * x2 + B[1]) * x2 + B[0];
    p / q
}

/// exp(x) for x ≤ 0 (softmax and cross-entropy arguments, max
/// subtracted): Cephes' `expf` reduction `x = n·ln 2 + r` with its degree-5
/// polynomial for e^r, and 2ⁿ built in the exponent bits. Branch-free, so
/// row loops vectorise; within 2 ulp of `f32::exp` (tested) and 0 below
/// −87.34 (where e^x is subnormal).
#[inline(always)]
pub fn fast_exp_neg(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const C1: f32 = 0.693_359_4;
    const C2: f32 = -2.121_944_4e-4;
    const P: [f32; 6] = [
        1.987_569_1e-4,
        1.398_199_9e-3,
        8.333_452e-3,
        4.166_579_6e-2,
        1.666_666_5e-1,
        5e-1,
    ];
    // 1.5 · 2²³: adding it rounds x·log₂e (in [−126, 0]) to the nearest
    // integer, which then sits in the low mantissa bits. No float-to-int
    // conversion (Rust's saturating `as` does not vectorize).
    const MAGIC: f32 = 12_582_912.0;
    let under = x < -87.336_54;
    let x = x.clamp(-87.336_54, 0.0);
    let t = x * LOG2E + MAGIC;
    let n = t - MAGIC;
    let ni = t.to_bits() as i32 - MAGIC.to_bits() as i32;
    let r = x - n * C1 - n * C2;
    let mut y = P[0];
    for &c in &P[1..] {
        y = y * r + c;
    }
    let y = y * r * r + r + 1.0;
    let scale = f32::from_bits(((ni + 127) as u32) << 23);
    if under {
        0.0
    } else {
        y * scale
    }
}

/// GELU-tanh ("gelu_new") of one value.
#[inline]
fn gelu(x: f32) -> f32 {
    0.5 * x * (1.0 + fast_tanh(SQRT_2_OVER_PI * (x + GELU_C * x * x * x)))
}

/// Its derivative.
#[inline]
fn gelu_grad(x: f32) -> f32 {
    let u = SQRT_2_OVER_PI * (x + GELU_C * x * x * x);
    let t = fast_tanh(u);
    0.5 * (1.0 + t) + 0.5 * x * (1.0 - t * t) * SQRT_2_OVER_PI * (1.0 + 3.0 * GELU_C * x * x)
}

fn contiguous<'a, T: candle_core::WithDType>(
    s: &'a CpuStorage,
    l: &Layout,
    what: &str,
) -> candle_core::Result<&'a [T]> {
    let Some((a, b)) = l.contiguous_offsets() else {
        candle_core::bail!("corplex {what}: input must be contiguous")
    };
    Ok(&s.as_slice::<T>()?[a..b])
}

struct Gelu;

impl CustomOp1 for Gelu {
    fn name(&self) -> &'static str {
        "corplex-gelu"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = contiguous::<f32>(s, l, "gelu")?;
        let mut y = vec![0f32; x.len()];
        y.par_chunks_mut(4096)
            .zip(x.par_chunks(4096))
            .for_each(|(y, x)| y.iter_mut().zip(x).for_each(|(y, &x)| *y = gelu(x)));
        Ok((CpuStorage::F32(y), l.shape().clone()))
    }

    fn bwd(
        &self,
        arg: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(arg.apply_op2_no_bwd(&grad.contiguous()?, &GeluGrad)?))
    }
}

struct GeluGrad;

impl candle_core::CustomOp2 for GeluGrad {
    fn name(&self) -> &'static str {
        "corplex-gelu-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = contiguous::<f32>(s1, l1, "gelu grad")?;
        let g = contiguous::<f32>(s2, l2, "gelu grad")?;
        let mut d = vec![0f32; x.len()];
        d.par_chunks_mut(4096)
            .zip(x.par_chunks(4096).zip(g.par_chunks(4096)))
            .for_each(|(d, (x, g))| {
                for i in 0..d.len() {
                    d[i] = g[i] * gelu_grad(x[i]);
                }
            });
        Ok((CpuStorage::F32(d), l1.shape().clone()))
    }
}

/// GELU with the tanh approximation, differentiable (fused on CPU f32).
pub fn gelu_tanh(x: &Tensor) -> candle_core::Result<Tensor> {
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
        x.contiguous()?.apply_op1(Gelu)
    } else {
        x.gelu()
    }
}

#[cfg(test)]
mod gelu_tests {
    use super::*;
    use candle_core::{Device, Var};

    #[test]
    fn fused_layer_norm_matches_the_composed_one_and_its_gradients() {
        let dev = Device::Cpu;
        let data: Vec<f32> = (0..3 * 5 * 8)
            .map(|i| ((i * 37 % 23) as f32 - 11.0) * 0.3)
            .collect();
        let x = Var::from_tensor(&Tensor::from_vec(data, (3, 5, 8), &dev).unwrap()).unwrap();
        let w = Var::from_tensor(
            &Tensor::new(&[1.0f32, 0.5, -0.3, 2.0, 1.1, 0.9, -1.2, 0.7], &dev).unwrap(),
        )
        .unwrap();
        let b = Var::from_tensor(
            &Tensor::new(&[0.1f32, -0.2, 0.3, 0.0, 0.5, -0.6, 0.7, 0.2], &dev).unwrap(),
        )
        .unwrap();
        let coef = Tensor::from_vec(
            (0..120).map(|i| (i % 7) as f32 - 3.0).collect::<Vec<_>>(),
            (3, 5, 8),
            &dev,
        )
        .unwrap();
        let fused = layer_norm(x.as_tensor(), w.as_tensor(), b.as_tensor(), 1e-5).unwrap();
        let mean = x.as_tensor().mean_keepdim(D::Minus1).unwrap();
        let xc = x.as_tensor().broadcast_sub(&mean).unwrap();
        let var = xc.sqr().unwrap().mean_keepdim(D::Minus1).unwrap();
        let composed = xc
            .broadcast_div(&(var + 1e-5).unwrap().sqrt().unwrap())
            .unwrap()
            .broadcast_mul(w.as_tensor())
            .unwrap()
            .broadcast_add(b.as_tensor())
            .unwrap();
        assert!(max_abs_diff(&fused, &composed).unwrap() < 1e-5);
        assert_same_gradients(&fused, &composed, &coef, &[&x, &w, &b], 1e-4);
    }

    /// The gradients of Σ coef ⊙ fused and Σ coef ⊙ composed agree on `vars`.
    fn assert_same_gradients(
        fused: &Tensor,
        composed: &Tensor,
        coef: &Tensor,
        vars: &[&Var],
        tol: f32,
    ) {
        let grads = |t: &Tensor| (t * coef).unwrap().sum_all().unwrap().backward().unwrap();
        let (gf, gc) = (grads(fused), grads(composed));
        for v in vars {
            let d = max_abs_diff(
                gf.get(v.as_tensor()).unwrap(),
                gc.get(v.as_tensor()).unwrap(),
            )
            .unwrap();
            assert!(d < tol, "{d}");
        }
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

    #[test]
    fn fast_exp_is_within_2_ulp_of_libm() {
        let mut worst = 0u32;
        for i in 0..=2_000_000 {
            let x = -(i as f32) * 4.4e-5;
            let (a, b) = (fast_exp_neg(x), x.exp());
            if b > f32::MIN_POSITIVE {
                worst = worst.max(a.to_bits().abs_diff(b.to_bits()));
            }
        }
        assert!(worst <= 2, "{worst} ulp");
        assert_eq!(fast_exp_neg(0.0), 1.0);
        assert_eq!(fast_exp_neg(-100.0), 0.0);
        assert_eq!(fast_exp_neg(f32::NEG_INFINITY), 0.0);
    }

    #[test]
    fn fast_tanh_is_within_5e7_of_libm() {
        let mut worst = 0f32;
        for i in -200_000..=200_000 {
            let x = i as f32 * 1e-4;
            worst = worst.max((fast_tanh(x) - x.tanh()).abs());
        }
        assert!(worst < 5e-7, "{worst}");
        assert_eq!(fast_tanh(50.0), fast_tanh(7.905_311));
        assert!((fast_tanh(-50.0) + 1.0).abs() < 1e-6);
    }

    #[test]
    fn gelu_matches_candle_and_its_gradient() {
        let dev = Device::Cpu;
        let x =
            Var::from_tensor(&Tensor::new(&[-3f32, -1.0, -0.1, 0.0, 0.4, 1.5, 4.0], &dev).unwrap())
                .unwrap();
        let a = gelu_tanh(x.as_tensor()).unwrap();
        let b = x.as_tensor().gelu().unwrap();
        let ga = a.sum_all().unwrap().backward().unwrap();
        let gb = b.sum_all().unwrap().backward().unwrap();
        let d = |p: &Tensor, q: &Tensor| max_abs_diff(p, q).unwrap();
        assert!(d(&a, &b) < 1e-6);
        assert!(
            d(
                ga.get(x.as_tensor()).unwrap(),
                gb.get(x.as_tensor()).unwrap()
            ) < 1e-5
        );
    }
}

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
mod ce_tests {
    use super::*;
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

/// Rows at most this many take the decoding kernels ([`linear_small`],
/// [`matmul_nt_small`]); more go to candle's matmul.
pub const SMALL_ROWS: usize = 4;

/// `x·W + b` for `x` `[m, k]`, `W` `[k, n]`: [`linear_small`] for a few rows
/// on CPU (decoding), one gemm onto the bias rows for more rows on CPU
/// (f32), candle's matmul elsewhere.
pub fn linear(x: &Tensor, w: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    let cpu_f32 = x.device().is_cpu() && x.dtype() == candle_core::DType::F32;
    if x.dim(0)? <= SMALL_ROWS && x.device().is_cpu() {
        linear_small(x, w, b)
    } else if cpu_f32 {
        x.contiguous()?.apply_op3(
            &w.contiguous()?,
            &b.contiguous()?,
            Linear { few_rows: false },
        )
    } else {
        x.matmul(w)?.broadcast_add(b)
    }
}

/// `x·W + b` on CPU, differentiable; the backward returns `dx` to candle
/// and, with a [`grad_sink`] active, writes `dW` and `db` there. With
/// `few_rows` (decoding, m ≤ [`SMALL_ROWS`]) the product is
/// [`few_rows_onto_bias`], else [`gemm_onto_bias`].
struct Linear {
    few_rows: bool,
}

impl candle_core::CustomOp3 for Linear {
    fn name(&self) -> &'static str {
        if self.few_rows {
            "corplex-linear-small"
        } else {
            "corplex-linear"
        }
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = contiguous::<f32>(s1, l1, "linear")?;
        let w = contiguous::<f32>(s2, l2, "linear")?;
        let b = contiguous::<f32>(s3, l3, "linear")?;
        let (m, k) = l1.shape().dims2()?;
        let (k2, n) = l2.shape().dims2()?;
        if k != k2 || b.len() != n || (self.few_rows && m > SMALL_ROWS) {
            candle_core::bail!("corplex linear: [{m}, {k}]·[{k2}, {n}] + [{}]", b.len())
        }
        let y = if self.few_rows {
            few_rows_onto_bias(x, w, b, m, k, n)
        } else {
            gemm_onto_bias(x, w, b, m, k, n)
        };
        Ok((CpuStorage::F32(y), Shape::from((m, n))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        linear_backward(x, w, b, grad)
    }
}

/// `b + x·W` for row-major `x` `[m, k]`, `W` `[k, n]`: gemm adds the product
/// onto rows of the bias (one output pass, no separate broadcast add).
fn gemm_onto_bias(x: &[f32], w: &[f32], b: &[f32], m: usize, k: usize, n: usize) -> Vec<f32> {
    let mut y: Vec<f32> = Vec::with_capacity(m * n);
    for _ in 0..m {
        y.extend_from_slice(b);
    }
    if k > 0 && m > 0 && n > 0 {
        // SAFETY: y is [m, n], x [m, k] and w [k, n], all row-major and
        // of the lengths checked above.
        unsafe {
            gemm::gemm(
                m,
                n,
                k,
                y.as_mut_ptr(),
                1,
                n as isize,
                true,
                x.as_ptr(),
                1,
                k as isize,
                w.as_ptr(),
                1,
                n as isize,
                1.0,
                1.0,
                false,
                false,
                false,
                gemm_parallelism(),
            );
        }
    }
    y
}

/// Gradients of a linear layer's input, weight and bias.
type LinearGrads = (Option<Tensor>, Option<Tensor>, Option<Tensor>);

/// The gradients of `y = x·W + b` given `dy`: `dx` for candle, and the
/// weight and bias gradients written to the thread's [`grad_sink`] when
/// one is active (`None` returned for them), else returned as tensors.
fn linear_backward(
    x: &Tensor,
    w: &Tensor,
    b: &Tensor,
    grad: &Tensor,
) -> candle_core::Result<LinearGrads> {
    let dx = grad.matmul(&w.t()?)?;
    let grad = grad.contiguous()?;
    if !grad_sink::active() || !x.device().is_cpu() || x.dtype() != candle_core::DType::F32 {
        return Ok((Some(dx), Some(x.t()?.matmul(&grad)?), Some(grad.sum(0)?)));
    }
    let (m, k) = x.dims2()?;
    let n = grad.dim(1)?;
    with_cpu_f32(x, "linear grad", |xs| {
        with_cpu_f32(&grad, "linear grad", |gs| {
            grad_sink::accumulate(w, |buf| at_b_into(buf, xs, gs, m, k, n))?;
            grad_sink::accumulate(b, |buf| column_sums_into(buf, gs, m, n))
        })
    })?;
    Ok((Some(dx), None, None))
}

/// gemm's threading as candle's matmul chooses it (`RAYON_NUM_THREADS`, so
/// that data-parallel shards stay single-threaded).
fn gemm_parallelism() -> gemm::Parallelism {
    match candle_core::utils::get_num_threads() {
        0 | 1 => gemm::Parallelism::None,
        n => gemm::Parallelism::Rayon(n),
    }
}

/// Run `f` on a CPU f32 tensor's values (made contiguous first).
fn with_cpu_f32<R>(
    t: &Tensor,
    what: &str,
    f: impl FnOnce(&[f32]) -> candle_core::Result<R>,
) -> candle_core::Result<R> {
    let t = t.contiguous()?;
    let (s, l) = t.storage_and_layout();
    let candle_core::Storage::Cpu(cs) = &*s else {
        candle_core::bail!("corplex {what}: not on the CPU")
    };
    f(contiguous::<f32>(cs, l, what)?)
}

/// `aᵀ·b` `[p, q]` for row-major `a` `[m, p]` and `b` `[m, q]` (a product's
/// weight gradient), written into a fresh sink buffer or added to one.
fn at_b_into(
    buf: grad_sink::Buf<'_>,
    a: &[f32],
    b: &[f32],
    m: usize,
    p: usize,
    q: usize,
) -> candle_core::Result<()> {
    if a.len() != m * p || b.len() != m * q {
        candle_core::bail!("corplex weight gradient: shapes differ")
    }
    let run = |dst: *mut f32, read_dst: bool| {
        // SAFETY: dst has room for [p, q] row-major (checked by the
        // callers below); a and b have the lengths checked above.
        unsafe {
            gemm::gemm(
                p,
                q,
                m,
                dst,
                1,
                q as isize,
                read_dst,
                a.as_ptr(),
                p as isize,
                1,
                b.as_ptr(),
                1,
                q as isize,
                if read_dst { 1.0 } else { 0.0 },
                1.0,
                false,
                false,
                false,
                gemm_parallelism(),
            )
        }
    };
    match buf {
        grad_sink::Buf::Fresh(v) => {
            if m == 0 {
                v.resize(p * q, 0.0);
                return Ok(());
            }
            v.clear();
            v.reserve_exact(p * q);
            run(v.as_mut_ptr(), false);
            // SAFETY: gemm without reading dst wrote all p·q values.
            unsafe { v.set_len(p * q) };
        }
        grad_sink::Buf::Acc(d) => {
            if d.len() != p * q {
                candle_core::bail!("corplex weight gradient: buffer size differs")
            }
            if m > 0 {
                run(d.as_mut_ptr(), true);
            }
        }
    }
    Ok(())
}

/// Column sums `[q]` of row-major `g` `[m, q]` (a bias gradient), in row
/// order, into a fresh sink buffer or added to one.
fn column_sums_into(
    buf: grad_sink::Buf<'_>,
    g: &[f32],
    m: usize,
    q: usize,
) -> candle_core::Result<()> {
    let mut sums = vec![0f32; q];
    for row in g.chunks_exact(q.max(1)).take(m) {
        for (s, &v) in sums.iter_mut().zip(row) {
            *s += v;
        }
    }
    match buf {
        grad_sink::Buf::Fresh(v) => *v = sums,
        grad_sink::Buf::Acc(d) => {
            if d.len() != q {
                candle_core::bail!("corplex bias gradient: buffer size differs")
            }
            for (d, s) in d.iter_mut().zip(sums) {
                *d += s;
            }
        }
    }
    Ok(())
}

/// Rows of the embedding table `w` `[V, e]` for `ids` (u32): `index_select`
/// whose backward adds the rows of the gradient into `w`'s [`grad_sink`]
/// buffer (in id order) when one is active, instead of candle's zero
/// tensor plus a copying `index_add`.
pub fn embedding(w: &Tensor, ids: &Tensor) -> candle_core::Result<Tensor> {
    if !w.device().is_cpu() || w.dtype() != candle_core::DType::F32 {
        return w.index_select(ids, 0);
    }
    w.contiguous()?.apply_op2(&ids.contiguous()?, Embedding)
}

struct Embedding;

impl candle_core::CustomOp2 for Embedding {
    fn name(&self) -> &'static str {
        "corplex-embedding"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let w = contiguous::<f32>(s1, l1, "embedding")?;
        let ids = contiguous::<u32>(s2, l2, "embedding")?;
        let (v, e) = l1.shape().dims2()?;
        let mut out = Vec::with_capacity(ids.len() * e);
        for &i in ids {
            let i = i as usize;
            if i >= v {
                candle_core::bail!("corplex embedding: id {i} outside the table of {v}")
            }
            out.extend_from_slice(&w[i * e..(i + 1) * e]);
        }
        Ok((CpuStorage::F32(out), Shape::from((ids.len(), e))))
    }

    fn bwd(
        &self,
        w: &Tensor,
        ids: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        if !grad_sink::active() {
            return Ok((Some(w.zeros_like()?.index_add(ids, &grad, 0)?), None));
        }
        let (v, e) = w.dims2()?;
        let id_list = ids.to_vec1::<u32>()?;
        with_cpu_f32(&grad, "embedding grad", |g| {
            grad_sink::accumulate(w, |buf| {
                let d: &mut [f32] = match buf {
                    grad_sink::Buf::Fresh(d) => {
                        d.resize(v * e, 0.0);
                        d
                    }
                    grad_sink::Buf::Acc(d) => d,
                };
                for (r, &i) in id_list.iter().enumerate() {
                    let i = i as usize;
                    for (d, &x) in d[i * e..(i + 1) * e].iter_mut().zip(&g[r * e..(r + 1) * e]) {
                        *d += x;
                    }
                }
                Ok(())
            })
        })?;
        Ok((None, None))
    }
}

/// `x·Wᵀ` for `x` `[m, k]`, `W` `[n, k]`: [`matmul_nt_small`] for a few
/// rows on CPU (decoding), candle's matmul otherwise.
pub fn matmul_nt(x: &Tensor, w: &Tensor) -> candle_core::Result<Tensor> {
    if x.dim(0)? <= SMALL_ROWS && x.device().is_cpu() {
        matmul_nt_small(x, w)
    } else {
        x.matmul(&w.t()?)
    }
}

/// Output columns per task of the decoding head.
const COL_BLOCK: usize = 256;
/// Weight rows per task of [`linear_small`].
const ROW_BLOCK: usize = 128;

/// `y = x·W + b` for a few rows: `x` `[m, k]` (m ≤ [`SMALL_ROWS`]), `W`
/// `[k, n]` row-major, `b` `[n]`. Decoding multiplies one position by every
/// weight matrix; gemm's one-row path runs on one thread, and this one
/// splits the weight's rows over the pool, each block streamed once. Every
/// output is summed in the same order whatever the thread count, so
/// results are deterministic. Differentiable (the backward is the usual
/// two matmuls).
pub fn linear_small(x: &Tensor, w: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    x.contiguous()?.apply_op3(
        &w.contiguous()?,
        &b.contiguous()?,
        Linear { few_rows: true },
    )
}

/// `b + x·W` for a few rows (see [`linear_small`]): the weight's rows in
/// fixed blocks over the pool, the partial sums added in block order.
fn few_rows_onto_bias(x: &[f32], w: &[f32], b: &[f32], m: usize, k: usize, n: usize) -> Vec<f32> {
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
/// [`linear_small`].
pub fn matmul_nt_small(x: &Tensor, w: &Tensor) -> candle_core::Result<Tensor> {
    x.contiguous()?.apply_op2(&w.contiguous()?, MatmulNtSmall)
}

struct MatmulNtSmall;

/// Dot product in 16 lanes (vectorizes without reassociating floats
/// differently from run to run).
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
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
mod small_tests {
    use super::*;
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

fn contiguous_mut<'a>(
    s: &'a mut CpuStorage,
    l: &Layout,
    what: &str,
) -> candle_core::Result<&'a mut [f32]> {
    let Some((a, b)) = l.contiguous_offsets() else {
        candle_core::bail!("corplex {what}: tensor must be contiguous")
    };
    match s {
        CpuStorage::F32(v) => Ok(&mut v[a..b]),
        _ => candle_core::bail!("corplex {what}: f32 only"),
    }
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
