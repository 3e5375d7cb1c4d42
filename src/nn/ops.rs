//! Fused LayerNorm with its backward pass, a fast inference GELU
//! ([`gelu_erf`]), rows of a matrix ([`gather_rows`]), and the CPU
//! storage access that corplex's custom candle ops share
//! ([`contiguous`], [`contiguous_mut`], [`with_cpu_f32`]).

use candle_core::{CpuStorage, Layout, Shape, Tensor, D};
use rayon::prelude::*;

/// A CPU storage's values of a contiguous layout (an error otherwise).
pub fn contiguous<'a, T: candle_core::WithDType>(
    s: &'a CpuStorage,
    l: &Layout,
    what: &str,
) -> candle_core::Result<&'a [T]> {
    let Some((a, b)) = l.contiguous_offsets() else {
        candle_core::bail!("corplex {what}: input must be contiguous")
    };
    Ok(&s.as_slice::<T>()?[a..b])
}

/// A CPU storage's f32 values of a contiguous layout, mutable (an error
/// otherwise).
pub fn contiguous_mut<'a>(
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

/// Run `f` on a CPU f32 tensor's values (made contiguous first).
pub fn with_cpu_f32<R>(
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

/// Rows `rows` of `x` `[M, H]` as `[R, H]`, zeros where a row is
/// `u32::MAX` (an error for any other row past `M`). CPU f32 tensors that
/// track no gradient are copied row by row; others go through candle's
/// `index_select` and a mask.
pub fn gather_rows(x: &Tensor, rows: &[u32]) -> candle_core::Result<Tensor> {
    let (m, h) = x.dims2()?;
    if let Some(r) = rows.iter().find(|&&r| r != u32::MAX && r as usize >= m) {
        candle_core::bail!("corplex gather_rows: row {r} of {m}")
    }
    if !x.device().is_cpu() || x.dtype() != candle_core::DType::F32 || x.track_op() {
        let idx: Vec<u32> = rows
            .iter()
            .map(|&r| if r == u32::MAX { 0 } else { r })
            .collect();
        let keep: Vec<f32> = rows.iter().map(|&r| (r != u32::MAX) as u8 as f32).collect();
        let idx = Tensor::from_vec(idx, rows.len(), x.device())?;
        let keep = Tensor::from_vec(keep, (rows.len(), 1), x.device())?.to_dtype(x.dtype())?;
        return x.index_select(&idx, 0)?.broadcast_mul(&keep);
    }
    let out = with_cpu_f32(x, "gather_rows", |xs| {
        let mut out = vec![0f32; rows.len() * h];
        for (o, &r) in out.chunks_mut(h.max(1)).zip(rows) {
            if r != u32::MAX {
                o.copy_from_slice(&xs[r as usize * h..(r as usize + 1) * h]);
            }
        }
        Ok(out)
    })?;
    Tensor::from_vec(out, (rows.len(), h), x.device())
}

/// Largest absolute difference between two tensors of one shape.
pub fn max_abs_diff(a: &Tensor, b: &Tensor) -> candle_core::Result<f32> {
    (a - b)?.abs()?.flatten_all()?.max(0)?.to_scalar::<f32>()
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

/// GELU with the exact (erf) form, `x·(1 + erf(x/√2))/2`, for inference on
/// CPU f32: a branch-free erf (Abramowitz & Stegun 7.1.26, absolute error
/// under 1.5e-7) and exp (Cephes range reduction and polynomial) that the
/// compiler vectorizes, in parallel chunks. It has no backward pass: use it
/// only on tensors that track no gradient ([`gelu_erf`] checks).
struct GeluErf;

/// Elements per parallel work unit of [`GeluErf`].
const GELU_CHUNK: usize = 1 << 14;

/// `e^x` for `x ≤ 0` (inputs below −87 give `e^−87`), branch-free.
#[inline(always)]
pub(crate) fn exp_neg(x: f32) -> f32 {
    let x = x.max(-87.0);
    let n = (x * std::f32::consts::LOG2_E).round();
    // x − n·ln 2 in two parts (Cephes)
    let r = x - n * 0.693_359_4 + n * 2.121_944_4e-4;
    let p = 1.987_569_1e-4_f32;
    let p = p * r + 1.398_199_9e-3;
    let p = p * r + 8.333_452e-3;
    let p = p * r + 4.166_579_6e-2;
    let p = p * r + 1.666_666_5e-1;
    let p = p * r + 5e-1;
    let e = p * r * r + r + 1.0;
    // 2^n through the exponent bits (n ≥ −126 here)
    e * f32::from_bits(((n as i32 + 127) as u32) << 23)
}

/// `x·(1 + erf(x/√2))/2`, branch-free.
#[inline(always)]
fn gelu_erf_one(x: f32) -> f32 {
    let z = (x * std::f32::consts::FRAC_1_SQRT_2).abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * z);
    let poly = t
        * (0.254_829_6
            + t * (-0.284_496_74 + t * (1.421_413_7 + t * (-1.453_152_1 + t * 1.061_405_4))));
    let erf_abs = 1.0 - poly * exp_neg(-z * z);
    let erf = erf_abs.copysign(x);
    0.5 * x * (1.0 + erf)
}

#[inline(always)]
fn gelu_erf_slice(y: &mut [f32], x: &[f32]) {
    for (y, &x) in y.iter_mut().zip(x) {
        *y = gelu_erf_one(x);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn gelu_erf_slice_avx2(y: &mut [f32], x: &[f32]) {
    gelu_erf_slice(y, x)
}

fn gelu_erf_chunk(y: &mut [f32], x: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has the features the function is compiled for.
        return unsafe { gelu_erf_slice_avx2(y, x) };
    }
    gelu_erf_slice(y, x)
}

impl candle_core::CustomOp1 for GeluErf {
    fn name(&self) -> &'static str {
        "corplex-gelu-erf"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = contiguous::<f32>(s, l, "gelu")?;
        let mut y = vec![0f32; x.len()];
        y.par_chunks_mut(GELU_CHUNK)
            .zip(x.par_chunks(GELU_CHUNK))
            .for_each(|(y, x)| gelu_erf_chunk(y, x));
        Ok((CpuStorage::F32(y), l.shape().clone()))
    }
}

/// GELU (erf form): the fast CPU kernel when `x` is CPU f32 and tracks no
/// gradient (inference), candle's `gelu_erf` otherwise (training, GPU).
pub fn gelu_erf(x: &Tensor) -> candle_core::Result<Tensor> {
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 && !x.track_op() {
        return x.contiguous()?.apply_op1_no_bwd(&GeluErf);
    }
    x.gelu_erf()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use candle_core::{Device, Var};

    #[test]
    fn fast_gelu_matches_candles_erf_gelu() {
        let dev = Device::Cpu;
        // every 1/64 from −12 to 12, and a tensor past one parallel chunk
        let data: Vec<f32> = (-768..=768)
            .map(|i| i as f32 / 64.0)
            .cycle()
            .take(GELU_CHUNK + 4000)
            .collect();
        let x = Tensor::from_vec(data, (GELU_CHUNK + 4000,), &dev).unwrap();
        let fast = gelu_erf(&x).unwrap();
        let exact = x.gelu_erf().unwrap();
        let d = max_abs_diff(&fast, &exact).unwrap();
        assert!(d < 2e-6, "largest difference {d}");
        // a tracked tensor takes candle's op (it has a backward pass)
        let v = Var::from_tensor(&x).unwrap();
        let g = gelu_erf(v.as_tensor()).unwrap();
        assert!(g.track_op());
        assert_eq!(max_abs_diff(&g, &exact).unwrap(), 0.0);
    }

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
    pub(crate) fn assert_same_gradients(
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
}
