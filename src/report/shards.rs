//! Sharded runs: the profile of one shard of a corpus (from a spec or from
//! texts in memory), and the merge of shard profiles back into the results
//! `analyze` gives for the whole corpus.
//!
//! A corpus is split with [`Shard`] (item `k` of the reader goes to shard
//! `k % N`); each shard is profiled apart ([`profile_spec`],
//! [`profile_texts`]); the profiles merge exactly ([`Profile::merge`],
//! [`merge_files`]) into the profile of the whole corpus, whose
//! [`corpus_result`] is what `analyze` computes over the whole corpus.

use std::path::PathBuf;

use indicatif::ProgressBar;

use crate::analyze::shard::{analyze_shard, Shard};
use crate::analyze::{accumulate, CorpusResult, Settings};
use crate::corpus::{CorpusSpec, ReadOptions};
use crate::error::{Error, Location, Result};
use crate::metrics::entropy::{Base, Norm};
use crate::metrics::Accumulator;
use crate::report::profile::{
    group_names, reader_key, tagger_key, Profile, Shards, PROFILE_FORMAT,
};

/// The `reader` of a profile made from texts in memory.
pub const TEXTS_READER: &str = "texts";

/// A spec as text: `NAME=PATH[,PATH...][#FIELD]` (the paths as given).
pub fn spec_key(spec: &CorpusSpec) -> String {
    let paths: Vec<String> = spec.paths.iter().map(|p| p.display().to_string()).collect();
    let mut s = format!("{}={}", spec.name, paths.join(","));
    if let Some(f) = &spec.field {
        s.push('#');
        s.push_str(f);
    }
    s
}

/// Read `spec` and profile its items, or one shard of them: the profile
/// `analyze --profile-out FILE [--shard I/N]` writes. `settings.vocabulary`
/// is turned on (profiles hold the vocabularies). The id and label are the
/// spec's name, the group is empty.
pub fn profile_spec(
    spec: &CorpusSpec,
    opts: &ReadOptions,
    settings: &Settings,
    shard: Option<Shard>,
    quiet: bool,
) -> Result<Profile> {
    let settings = Settings {
        vocabulary: true,
        ..settings.clone()
    };
    let r = analyze_shard(spec, opts, &settings, shard, quiet)?;
    profile_of(&r, spec, opts, &settings, shard)
}

/// The profile of an analysis already run by [`analyze_shard`] over
/// `shard` of `spec`, with `settings` (which must have kept the
/// vocabulary when types were measured: a usage error otherwise).
pub fn profile_of(
    result: &CorpusResult,
    spec: &CorpusSpec,
    opts: &ReadOptions,
    settings: &Settings,
    shard: Option<Shard>,
) -> Result<Profile> {
    let mut p = profile_from(
        &result.accumulator,
        &spec.name,
        &spec_key(spec),
        reader_key(opts),
        settings,
        shard,
    )?;
    p.skipped = result.skipped;
    p.skipped_at.clone_from(&result.skipped_at);
    Ok(p)
}

fn profile_from(
    acc: &Accumulator,
    id: &str,
    spec: &str,
    reader: String,
    settings: &Settings,
    shard: Option<Shard>,
) -> Result<Profile> {
    let g = &settings.groups;
    if g.readability_all || g.lexdiv || g.diversity {
        return Err(Error::Usage(
            "the appended groups (readability_all, lexdiv, diversity) do not merge across shards: \
             profile the study's groups (--metrics all), or analyse the whole corpus in one run"
                .into(),
        ));
    }
    if settings.groups.types && !settings.vocabulary {
        return Err(Error::Usage(
            "a profile needs the vocabulary: analyse with `Settings::vocabulary` on".into(),
        ));
    }
    let mut p = Profile::from_accumulator(acc, id, id, "", spec, settings.tree_style);
    p.metrics = group_names(&settings.groups);
    p.tagger = tagger_key(&settings.pipeline);
    p.reader = reader;
    p.shards = shard.and_then(Shards::of);
    Ok(p)
}

/// Profile texts held in memory (library and Python use), or one shard of
/// them, as a reader would: each text is trimmed, an empty one is no item
/// and takes no position, and item `k` is in shard `k % N`. So the texts
/// of a file's items give that file's metrics. The profile's id and label
/// are `id`, its spec is empty and its reader is [`TEXTS_READER`]. A
/// usage error when no text is non-empty (a shard may be empty).
pub fn profile_texts<I, S>(
    texts: I,
    id: &str,
    settings: &Settings,
    shard: Option<Shard>,
) -> Result<Profile>
where
    I: IntoIterator<Item = S>,
    S: AsRef<str>,
{
    let settings = Settings {
        vocabulary: true,
        ..settings.clone()
    };
    let cx = settings.context()?;
    let mut position = 0u64;
    let mut mine = Vec::new();
    for t in texts {
        let t = t.as_ref().trim();
        if t.is_empty() {
            continue;
        }
        if shard.is_none_or(|s| s.takes(position)) {
            mine.push(t.to_string());
        }
        position += 1;
    }
    if position == 0 {
        return Err(Error::Usage(format!("{id}: no items: every text is empty")));
    }
    let acc = accumulate(mine, &cx)?;
    profile_from(&acc, id, "", TEXTS_READER.into(), &settings, shard)
}

/// What `analyze` reports for the corpus of a profile: its metrics
/// recomputed with the entropy `base` and `norm`, and its skipped records.
pub fn corpus_result(p: &Profile, base: Base, norm: Norm) -> CorpusResult {
    CorpusResult {
        summary: p.summary(base, norm),
        skipped: p.skipped,
        skipped_at: p.skipped_at.clone(),
        accumulator: Default::default(),
    }
}

/// Load profile files and merge those of each corpus (by id, in the order
/// the corpora first appear): one profile per corpus. Errors name the
/// file: an unreadable or malformed one (with the line for JSON errors),
/// one of another format, or one that does not merge with the files before it (see
/// [`Profile::merge`]). Whether every shard is in is left to the caller
/// ([`Profile::is_complete`]). A progress bar counts the files unless
/// `quiet`.
pub fn merge_files(paths: &[PathBuf], quiet: bool) -> Result<Vec<Profile>> {
    let pb = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(paths.len() as u64)
    };
    pb.set_message("profiles");
    let mut merged: Vec<Profile> = Vec::new();
    for path in paths {
        let p = Profile::load(path)?;
        if p.format != PROFILE_FORMAT {
            return Err(Error::input(
                Location::file(path).with_field(Some("format")),
                format!(
                    "a format-{} profile does not merge (this corplex merges format {PROFILE_FORMAT}: make it again)",
                    p.format
                ),
            ));
        }
        match merged.iter_mut().find(|m| m.id == p.id) {
            Some(m) => m
                .merge(&p)
                .map_err(|e| Error::input(Location::file(path), e.to_string()))?,
            None => merged.push(p),
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    Ok(merged)
}
