//! `corplex merge`: shard profiles (`analyze --shard I/N --profile-out`)
//! merged into what `analyze` prints and writes for the whole corpus.

use std::path::PathBuf;

use clap::Args;

use super::choice;
use crate::analyze::output;
use crate::error::{Error, Result};
use crate::metrics::entropy::{Base, Norm};
use crate::report::shards::{corpus_result, merge_files};

/// `corplex merge`
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// Profiles written by `analyze --profile-out` (the shards of each corpus, any order).
    #[arg(required = true, value_name = "PROFILE")]
    pub profiles: Vec<PathBuf>,
    /// Write metrics.csv, metrics.json and metrics.md into this folder.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print the JSON to stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Write the merged profile to FILE (one corpus only).
    #[arg(long, value_name = "FILE")]
    pub profile_out: Option<PathBuf>,
    /// Merge even when shards are missing (the metrics then cover only the shards given).
    #[arg(long)]
    pub partial: bool,
    /// Entropy log base.
    #[arg(long, value_parser = choice::<Base>(Base::NAMES), default_value_t = Base::Two)]
    pub entropy_base: Base,
    /// Entropy normalization: by the family's tokens or by all tokens.
    #[arg(long, value_parser = choice::<Norm>(Norm::NAMES), default_value_t = Norm::Family)]
    pub entropy_norm: Norm,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Run `corplex merge`: the table (or JSON) on stdout, the files in `--out`,
/// the merged profile in `--profile-out`.
pub fn run(args: &MergeArgs) -> Result<()> {
    let merged = merge_files(&args.profiles, args.quiet)?;
    if !args.partial {
        for p in &merged {
            if let Some(s) = &p.shards {
                let missing: Vec<String> = s.missing().iter().map(u32::to_string).collect();
                return Err(Error::Usage(format!(
                    "corpus `{}`: shard(s) {} of {} missing (give every shard's profile, or --partial)",
                    p.id,
                    missing.join(", "),
                    s.count
                )));
            }
        }
    }
    if let Some(path) = &args.profile_out {
        let [p] = &merged[..] else {
            return Err(Error::Usage(format!(
                "--profile-out writes one corpus's profile, but the profiles hold {} corpora",
                merged.len()
            )));
        };
        crate::io::write_atomic(path, p.to_json().as_bytes())?;
    }
    let results: Vec<_> = merged
        .iter()
        .map(|p| corpus_result(p, args.entropy_base, args.entropy_norm))
        .collect();
    if let Some(dir) = &args.out {
        output::write_all(dir, &results)?;
    }
    if args.json {
        print!("{}", output::json(&results));
    } else {
        println!("{}", output::table(&results));
    }
    Ok(())
}
