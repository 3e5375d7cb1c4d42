//! GELU (tanh approximation) fused on CPU f32 with its backward pass, and
//! the branch-free `tanh` and `exp` it and the cross-entropy kernels use.

use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor};
use rayon::prelude::*;

use crate::nn::ops::contiguous;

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
mod tests {
    use super::*;
    use crate::nn::ops::max_abs_diff;
    use candle_core::{Device, Var};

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
