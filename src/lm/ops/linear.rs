//! Linear layers, the embedding lookup and `x·Wᵀ`: one gemm onto the bias
//! on CPU f32, their weight gradients written to the [`grad_sink`]; a few
//! rows (decoding) go to the [`super::decode`] kernels.

use candle_core::{CpuStorage, Layout, Shape, Tensor};

use super::decode::{few_rows_onto_bias, matmul_nt_small, SMALL_ROWS};
use super::grad_sink;
use crate::nn::ops::{contiguous, with_cpu_f32};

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

/// `aᵀ·b` `[p, q]` for row-major `a` `[m, p]` and `b` `[m, q]` (a product's
/// weight gradient), written into a fresh sink buffer or added to one.
pub(super) fn at_b_into(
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
