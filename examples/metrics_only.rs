//! The library without the CLI: readability and types of texts in memory.
//! Builds with `--no-default-features` (no candle, polars or HTTP crates).
//!
//! `cargo run --release --no-default-features --example metrics_only`

fn main() -> corplex::Result<()> {
    use corplex::analyze::{accumulate, Settings};
    let settings = Settings {
        groups: "readability,types".parse()?,
        ..Settings::default()
    };
    let cx = settings.context()?;
    let texts = vec![
        "Pick up the red block and put it in the bowl.".to_string(),
        "Move the green cube to the left corner.".to_string(),
    ];
    let acc = accumulate(texts, &cx)?;
    let summary = acc.summary("mine", &cx);
    println!(
        "{} items, {:?} words, {:?} types, kincaid {:?}",
        summary.items, summary.words, summary.types, summary.kincaid
    );
    Ok(())
}
