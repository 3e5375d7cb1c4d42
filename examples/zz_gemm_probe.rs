use candle_core::{DType, Device, Tensor};
use std::time::Instant;
fn main() -> candle_core::Result<()> {
    let dev = Device::Cpu;
    for &(m, k, n) in &[
        (4096usize, 384usize, 384usize),
        (4096, 384, 1536),
        (4096, 1536, 384),
        (512, 384, 1536),
        (64, 384, 1536),
    ] {
        let a = Tensor::randn(0f32, 1.0, (m, k), &dev)?;
        let w = Tensor::randn(0f32, 1.0, (n, k), &dev)?;
        let wt = w.t()?;
        let wc = wt.contiguous()?;
        for (name, ww) in [("t", &wt), ("c", &wc)] {
            let _ = a.matmul(ww)?;
            let t = Instant::now();
            let reps = 20;
            for _ in 0..reps {
                let _ = a.matmul(ww)?;
            }
            let s = t.elapsed().as_secs_f64() / reps as f64;
            println!(
                "{m}x{k}x{n} {name}: {:.1} GFLOP/s",
                2.0 * (m * k * n) as f64 / s / 1e9
            );
        }
    }
    let x = Tensor::randn(0f32, 1.0, (4096, 1536), &dev)?;
    let t = Instant::now();
    for _ in 0..10 {
        let _ = x.gelu_erf()?;
    }
    println!(
        "gelu_erf 4096x1536: {:.2} ms",
        t.elapsed().as_secs_f64() * 100.0
    );
    let t = Instant::now();
    for _ in 0..10 {
        let _ = x.gelu()?;
    }
    println!(
        "gelu tanh 4096x1536: {:.2} ms",
        t.elapsed().as_secs_f64() * 100.0
    );
    let _ = DType::F32;
    Ok(())
}
