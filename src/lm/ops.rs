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
        let CpuStorage::F32(src) = storage else {
            candle_core::bail!("corplex softmax: f32 only")
        };
        let Some((a, b)) = layout.contiguous_offsets() else {
            candle_core::bail!("corplex softmax: input must be contiguous")
        };
        let src = &src[a..b];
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
        let d = |p: &Tensor, q: &Tensor| {
            (p - q)
                .unwrap()
                .abs()
                .unwrap()
                .flatten_all()
                .unwrap()
                .max(0)
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
        };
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

fn f32_slice<'a>(s: &'a CpuStorage, l: &Layout, what: &str) -> candle_core::Result<&'a [f32]> {
    let CpuStorage::F32(v) = s else {
        candle_core::bail!("corplex {what}: f32 only")
    };
    let Some((a, b)) = l.contiguous_offsets() else {
        candle_core::bail!("corplex {what}: input must be contiguous")
    };
    Ok(&v[a..b])
}

struct Gelu;

impl CustomOp1 for Gelu {
    fn name(&self) -> &'static str {
        "corplex-gelu"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = f32_slice(s, l, "gelu")?;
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
        let x = f32_slice(s1, l1, "gelu grad")?;
        let g = f32_slice(s2, l2, "gelu grad")?;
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
        let d = |p: &Tensor, q: &Tensor| {
            (p - q)
                .unwrap()
                .abs()
                .unwrap()
                .max(0)
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
        };
        assert!(d(&a, &b) < 1e-6);
        assert!(
            d(
                ga.get(x.as_tensor()).unwrap(),
                gb.get(x.as_tensor()).unwrap()
            ) < 1e-5
        );
    }
}
