//! Weight gradients written beside candle's autograd store, not through it.
//!
//! candle's backward pass accumulates every gradient the same way: a
//! zero tensor the size of the parameter is allocated, and each
//! contribution is added to it. Its matmul also zero-fills every output
//! before gemm writes it. For a weight matrix that is five or six passes
//! over parameter-sized memory per step on top of gemm's own write — at
//! 124 M parameters several gigabytes a step, which on two cores costs as
//! much as a good part of the arithmetic.
//!
//! So the ops that produce weight gradients ([`linear`](fn@super::linear),
//! [`embedding`](super::embedding) and the tied head of
//! [`head_cross_entropy`](super::head_cross_entropy)) write them here when a sink is
//! active on the thread that runs the backward pass ([`collect`]): gemm
//! writes the first contribution straight into a fresh buffer, and later
//! ones add into it in place. Without a sink the ops return their
//! gradients to candle as usual, so `Tensor::backward` alone stays correct.

use std::cell::RefCell;
use std::collections::HashMap;

use candle_core::{Shape, Tensor, TensorId};

struct Slot {
    data: Vec<f32>,
    shape: Shape,
}

thread_local! {
    static SINK: RefCell<Option<HashMap<TensorId, Slot>>> = const { RefCell::new(None) };
}

/// Run `f` (a backward pass) with a sink on this thread. Returns `f`'s
/// result and the weight gradients the ops wrote, by parameter id.
pub fn collect<R>(
    f: impl FnOnce() -> candle_core::Result<R>,
) -> candle_core::Result<(R, HashMap<TensorId, Tensor>)> {
    type Slots = Option<HashMap<TensorId, Slot>>;
    // Puts the outer sink (normally none) back, also when `f` panics.
    struct Restore(Option<Slots>);
    impl Drop for Restore {
        fn drop(&mut self) {
            if let Some(prev) = self.0.take() {
                SINK.with(|s| *s.borrow_mut() = prev);
            }
        }
    }
    let mut guard = Restore(Some(SINK.with(|s| s.borrow_mut().replace(HashMap::new()))));
    let r = f()?;
    let prev = guard.0.take().unwrap_or_default();
    let slots = SINK
        .with(|s| std::mem::replace(&mut *s.borrow_mut(), prev))
        .unwrap_or_default();
    let grads = slots
        .into_iter()
        .map(|(id, s)| {
            Ok((
                id,
                Tensor::from_vec(s.data, s.shape, &candle_core::Device::Cpu)?,
            ))
        })
        .collect::<candle_core::Result<_>>()?;
    Ok((r, grads))
}

/// Whether a sink is active on this thread.
pub fn active() -> bool {
    SINK.with(|s| s.borrow().is_some())
}

/// The buffer a gradient contribution goes to.
pub enum Buf<'a> {
    /// The parameter's first contribution: an empty vector with room for
    /// the whole gradient, which the writer fills completely.
    Fresh(&'a mut Vec<f32>),
    /// Earlier contributions, which the writer adds to.
    Acc(&'a mut [f32]),
}

/// Give `param`'s gradient buffer to `write`; `Ok(false)` (and `write` not
/// called) when no sink is active on this thread.
pub fn accumulate(
    param: &Tensor,
    write: impl FnOnce(Buf<'_>) -> candle_core::Result<()>,
) -> candle_core::Result<bool> {
    SINK.with(|s| {
        let mut s = s.borrow_mut();
        let Some(map) = s.as_mut() else {
            return Ok(false);
        };
        let n = param.elem_count();
        match map.get_mut(&param.id()) {
            Some(slot) => write(Buf::Acc(&mut slot.data))?,
            None => {
                let mut data = Vec::with_capacity(n);
                write(Buf::Fresh(&mut data))?;
                if data.len() != n {
                    candle_core::bail!(
                        "corplex gradient sink: {} of {n} values written",
                        data.len()
                    )
                }
                map.insert(
                    param.id(),
                    Slot {
                        data,
                        shape: param.shape().clone(),
                    },
                );
            }
        }
        Ok(true)
    })
}
