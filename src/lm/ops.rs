//! Fused CPU kernels with a backward pass, for training speed.
//!
//! candle's own fused softmax has no backward; the composed one allocates
//! five full-size tensors. [`softmax_last_dim`] is one pass forward and
//! three tensor ops backward.

use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor, D};
use rayon::prelude::*;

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
            .for_each(|(d, s)| {
                let max = s.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let mut sum = 0f32;
                for (d, &x) in d.iter_mut().zip(s) {
                    let e = (x - max).exp();
                    *d = e;
                    sum += e;
                }
                let inv = 1.0 / sum;
                d.iter_mut().for_each(|x| *x *= inv);
            });
        Ok((CpuStorage::F32(dst), Shape::from_dims(dims)))
    }

    fn bwd(
        &self,
        _arg: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        // dx = s ⊙ (g − Σ g⊙s)
        let gs = (grad * res)?;
        let sum = gs.sum_keepdim(D::Minus1)?;
        Ok(Some((gs - res.broadcast_mul(&sum)?)?))
    }
}

/// LayerNorm over the last dimension: `(x − mean) / √(var + eps) · w + b`
/// (population variance, as PyTorch).
pub fn layer_norm(x: &Tensor, w: &Tensor, b: &Tensor, eps: f64) -> candle_core::Result<Tensor> {
    let mean = x.mean_keepdim(D::Minus1)?;
    let xc = x.broadcast_sub(&mean)?;
    let var = xc.sqr()?.mean_keepdim(D::Minus1)?;
    xc.broadcast_div(&(var + eps)?.sqrt()?)?
        .broadcast_mul(w)?
        .broadcast_add(b)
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

/// GELU-tanh ("gelu_new") of one value.
#[inline]
fn gelu(x: f32) -> f32 {
    0.5 * x * (1.0 + (SQRT_2_OVER_PI * (x + GELU_C * x * x * x)).tanh())
}

/// Its derivative.
#[inline]
fn gelu_grad(x: f32) -> f32 {
    let u = SQRT_2_OVER_PI * (x + GELU_C * x * x * x);
    let t = u.tanh();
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
        let mut out = vec![0f32; n];
        out.par_iter_mut()
            .zip(x.par_chunks(v).zip(t.par_iter()))
            .for_each(|(o, (row, &tg))| {
                let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let sum: f32 = row.iter().map(|&z| (z - max).exp()).sum();
                *o = max + sum.ln() - row[tg as usize];
            });
        Ok((CpuStorage::F32(out), Shape::from(n)))
    }

    fn bwd(
        &self,
        logits: &Tensor,
        targets: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let g = logits.apply_op3_no_bwd(targets, &grad.contiguous()?, &CrossEntropyGrad)?;
        Ok((Some(g), None))
    }
}

struct CrossEntropyGrad;

impl candle_core::CustomOp3 for CrossEntropyGrad {
    fn name(&self) -> &'static str {
        "corplex-cross-entropy-grad"
    }

    /// (softmax(row) − onehot(target)) · grad[row].
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = contiguous::<f32>(s1, l1, "cross entropy grad")?;
        let t = contiguous::<u32>(s2, l2, "cross entropy grad")?;
        let g = contiguous::<f32>(s3, l3, "cross entropy grad")?;
        let (_, v) = l1.shape().dims2()?;
        let mut d = vec![0f32; x.len()];
        d.par_chunks_mut(v)
            .zip(x.par_chunks(v))
            .zip(t.par_iter().zip(g.par_iter()))
            .for_each(|((d, row), (&tg, &gr))| {
                let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let mut sum = 0f32;
                for (d, &z) in d.iter_mut().zip(row) {
                    let e = (z - max).exp();
                    *d = e;
                    sum += e;
                }
                let k = gr / sum;
                d.iter_mut().for_each(|e| *e *= k);
                d[tg as usize] -= gr;
            });
        Ok((CpuStorage::F32(d), l1.shape().clone()))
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
