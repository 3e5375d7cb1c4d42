//! The CPU's f32 matrix-product rate at the accurate encoder's shapes
//! (MiniLM: width 384, MLP 1,536), through candle as the encoder calls it
//! (`x · wᵀ` with `w` stored `[out, in]`), so the accurate pipeline's speed
//! can be read against what the machine's matrix products allow.
//!
//! `cargo run --release --example gemm_rate [ROWS] [REPS]`
//! (`RAYON_NUM_THREADS=1` for one core).

use candle_core::{Device, Tensor};

fn main() -> candle_core::Result<()> {
    let mut args = std::env::args().skip(1);
    let rows: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(4096);
    let reps: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(20);
    let dev = Device::Cpu;
    println!("threads {}", candle_core::utils::get_num_threads());
    // (in, out) of the encoder's linear layers: Q/K/V/output, MLP up, down
    for (k, n) in [(384usize, 384usize), (384, 1536), (1536, 384)] {
        let x = Tensor::randn(0f32, 1.0, (rows, k), &dev)?;
        let w = Tensor::randn(0f32, 1.0, (n, k), &dev)?;
        let wt = w.t()?;
        x.matmul(&wt)?; // warm-up
        let t = std::time::Instant::now();
        for _ in 0..reps {
            x.matmul(&wt)?;
        }
        let s = t.elapsed().as_secs_f64() / reps as f64;
        println!(
            "[{rows}x{k}] x [{k}x{n}]: {:.1} GFLOP/s",
            2.0 * (rows * k * n) as f64 / s / 1e9
        );
    }
    Ok(())
}
