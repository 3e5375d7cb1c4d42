//! The analysis pipeline: reader → [`Doc`] → metric accumulators, in
//! parallel over chunks of items, merged exactly.

use std::cell::{Cell, RefCell};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::Serialize;

pub mod output;
pub mod shard;

use crate::corpus::{self, CorpusSpec, Item, ReadOptions, ReadReport};
use crate::doc::Doc;
use crate::error::{Error, Location, Result};
use crate::metrics::entropy::{Base, Norm};
use crate::metrics::extended::ExtOptions;
use crate::metrics::items::{ItemStats, ItemTable};
use crate::metrics::{Accumulator, Context, Groups, Summary};
use crate::syntax::tree::TreeStyle;
use crate::syntax::{Pipeline, PipelineChoice};
use crate::text::syllables::Syllables;

/// What to measure and how.
#[derive(Debug, Clone, Default)]
pub struct Settings {
    /// Metric groups.
    pub groups: Groups,
    /// Tree style for depth.
    pub tree_style: TreeStyle,
    /// Entropy log base.
    pub entropy_base: Base,
    /// Entropy normalization.
    pub entropy_norm: Norm,
    /// Keep the lowercased vocabulary (profiles need it; counts do not).
    pub vocabulary: bool,
    /// Which syntax pipeline tags and parses (when a group needs syntax).
    pub pipeline: PipelineChoice,
    /// Options of the appended metric groups.
    pub extended: ExtOptions,
}

impl Settings {
    /// The metrics context, loading the default models when needed.
    pub fn context(&self) -> Result<Context<'static>> {
        let pipeline = if self.groups.needs_syntax() {
            Some(Pipeline::cached(&self.pipeline)?)
        } else {
            None
        };
        Ok(Context {
            groups: self.groups,
            syllables: Syllables::global(),
            pipeline,
            tree_style: self.tree_style,
            entropy_base: self.entropy_base,
            entropy_norm: self.entropy_norm,
            vocabulary: self.vocabulary,
            extended: self.extended,
        })
    }
}

/// Documents per call of [`Pipeline::annotate_many`] in [`accumulate`].
const BATCH_DOCS: usize = 256;

/// Items per parallel chunk.
const CHUNK_ITEMS: usize = 4096;
/// Bytes of text per parallel chunk (whichever limit comes first).
const CHUNK_BYTES: usize = 64 << 10;
/// Chunks being analysed or queued at once while the reader goes on.
const MAX_IN_FLIGHT: usize = 8;

/// Items for one task, in one buffer: a chunk is one allocation, not one
/// per item (items would be allocated by the reader's thread and freed by
/// a worker's, which glibc's allocator handles slowly).
#[derive(Default)]
struct TextChunk {
    buf: String,
    /// End offset of each item in `buf`.
    ends: Vec<usize>,
}

impl TextChunk {
    fn push(&mut self, text: &str) {
        self.buf.push_str(text);
        self.ends.push(self.buf.len());
    }

    fn texts(&self) -> impl Iterator<Item = &str> {
        let starts = std::iter::once(0).chain(self.ends.iter().copied());
        starts.zip(&self.ends).map(|(s, &e)| &self.buf[s..e])
    }
}

/// The result of analysing one corpus.
#[derive(Debug, Clone, Serialize)]
pub struct CorpusResult {
    /// The metrics.
    #[serde(flatten)]
    pub summary: Summary,
    /// Malformed records skipped with `--skip-bad`.
    pub skipped: u64,
    /// Where the first skipped records were.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub skipped_at: Vec<String>,
    /// The accumulated counts (for profiles).
    #[serde(skip)]
    pub accumulator: Accumulator,
}

/// Tag a tokenized `doc` when the context has a pipeline (and parse it
/// when depth is asked for), then add it to `acc`.
fn add_doc(acc: &mut Accumulator, doc: &mut Doc, cx: &Context) -> Result<()> {
    if let Some(p) = cx.pipeline {
        p.annotate_with(doc, cx.groups.syntax)?;
    }
    acc.add(doc, cx);
    Ok(())
}

/// [`add_doc`], returning the document's own contribution.
fn add_doc_item(acc: &mut Accumulator, doc: &mut Doc, cx: &Context) -> Result<ItemStats> {
    if let Some(p) = cx.pipeline {
        p.annotate_with(doc, cx.groups.syntax)?;
    }
    Ok(acc.add_item(doc, cx))
}

/// Analyse documents already in memory (library use): tokenize, tag and
/// parse when the context has a pipeline, and accumulate (items keep their
/// order for the order-dependent measures). The texts are taken as they
/// are (readers trim them and drop empty ones first, see
/// [`corpus::clean`]); owned `String`s or borrowed `&str`s.
pub fn accumulate<I, S>(texts: I, cx: &Context) -> Result<Accumulator>
where
    I: IntoParallelIterator<Item = S>,
    I::Iter: IndexedParallelIterator,
    S: AsRef<str> + Send + Sync,
{
    if let Some(p) = cx.pipeline.filter(|p| p.batches_documents()) {
        // the accurate network takes many documents' sentences per batch
        let texts: Vec<S> = texts.into_par_iter().collect();
        return texts
            .par_chunks(BATCH_DOCS)
            .enumerate()
            .try_fold(Accumulator::default, |mut acc, (c, chunk)| {
                let mut docs: Vec<Doc> = chunk.iter().map(|t| Doc::new(t.as_ref())).collect();
                p.annotate_many(&mut docs, cx.groups.syntax)?;
                for (k, doc) in docs.iter().enumerate() {
                    acc.key = (c * BATCH_DOCS + k) as u64;
                    acc.add(doc, cx);
                }
                Ok(acc)
            })
            .try_reduce(Accumulator::default, |mut a, b| {
                a.merge(b);
                Ok(a)
            });
    }
    texts
        .into_par_iter()
        .enumerate()
        .try_fold(
            || (Accumulator::default(), Doc::default()),
            |(mut acc, mut doc), (i, text)| {
                // one Doc per worker split, its buffers reused item after item
                doc.reset_from(text.as_ref());
                acc.key = i as u64;
                add_doc(&mut acc, &mut doc, cx)?;
                Ok((acc, doc))
            },
        )
        .map(|r| r.map(|(acc, _)| acc))
        .try_reduce(Accumulator::default, |mut a, b| {
            a.merge(b);
            Ok(a)
        })
}

/// Run `f`, turning a panic into its message.
fn catch_panic<T>(f: impl FnOnce() -> T) -> std::result::Result<T, String> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).map_err(|p| {
        p.downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "(no message)".into())
    })
}

fn progress_bar(total: u64, name: &str, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(total);
    pb.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {bytes}/{total_bytes} {msg} ({eta})")
            .expect("static template")
            .progress_chars("=> "),
    );
    pb.set_prefix(name.to_string());
    pb
}

/// Read and analyse one corpus, streaming in chunks.
pub fn analyze_spec(
    spec: &CorpusSpec,
    opts: &ReadOptions,
    settings: &Settings,
    quiet: bool,
) -> Result<CorpusResult> {
    run_spec(spec, opts, settings, quiet, None, None)
}

/// [`analyze_spec`], also keeping every item's own contribution to the
/// metrics (in corpus order) for recomputing them on resamples.
pub fn analyze_spec_items(
    spec: &CorpusSpec,
    opts: &ReadOptions,
    settings: &Settings,
    quiet: bool,
) -> Result<(CorpusResult, ItemTable)> {
    let mut table = ItemTable::default();
    let r = run_spec(spec, opts, settings, quiet, Some(&mut table), None)?;
    Ok((r, table))
}

/// Chunks finished out of order, held until the chunks before them are in.
struct ItemSink<'a> {
    table: Option<&'a mut ItemTable>,
    pending: BTreeMap<usize, Vec<ItemStats>>,
    next: usize,
}

impl ItemSink<'_> {
    fn take(&mut self, chunk: usize, items: Vec<ItemStats>) {
        let Some(table) = self.table.as_deref_mut() else {
            return;
        };
        self.pending.insert(chunk, items);
        while let Some(items) = self.pending.remove(&self.next) {
            items.into_iter().for_each(|it| table.push(it));
            self.next += 1;
        }
    }
}

fn run_spec(
    spec: &CorpusSpec,
    opts: &ReadOptions,
    settings: &Settings,
    quiet: bool,
    table: Option<&mut ItemTable>,
    shard: Option<shard::Shard>,
) -> Result<CorpusResult> {
    let cx = settings.context()?;
    let counter = Arc::new(AtomicU64::new(0));
    let pb = progress_bar(corpus::total_bytes(spec), &spec.name, quiet);
    // Each chunk is one task on the thread pool, analysed item by item into
    // an accumulator taken from a shared free list and put back after, so
    // there are about as many accumulators as busy threads and they are
    // merged once, at the end (merging a corpus's types chunk by chunk would
    // cost more than filling them). At most MAX_IN_FLIGHT chunks are held
    // at once. Merging is exact and order-independent, so the result does
    // not depend on scheduling. With a table, each chunk's per-item
    // statistics come back with its index and enter the table in corpus
    // order.
    let per_item = table.is_some();
    let sink = RefCell::new(ItemSink {
        table,
        pending: BTreeMap::new(),
        next: 0,
    });
    let pool: Arc<std::sync::Mutex<Vec<Accumulator>>> = Arc::default();
    // the first failure inside a worker (a BERT tagger's), returned at the end
    let failed: Arc<std::sync::Mutex<Option<Error>>> = Arc::default();
    let (tx, rx) = std::sync::mpsc::channel::<(usize, Vec<ItemStats>)>();
    let mut in_flight = 0usize;
    let mut items = 0u64;
    let chunks = Cell::new(0usize);
    let mut chunk = TextChunk::default();
    let collect = |in_flight: &mut usize, limit: usize| {
        while *in_flight > limit {
            let (i, done) = rx.recv().expect("analysis workers signal once per chunk");
            sink.borrow_mut().take(i, done);
            *in_flight -= 1;
            pb.set_position(counter.load(Ordering::Relaxed));
        }
    };
    // One chunk's work: analyse its items into an accumulator from the
    // free list, put it back, signal the chunk's statistics.
    let work_on = move |work: TextChunk,
                        index: usize,
                        tx: std::sync::mpsc::Sender<(usize, Vec<ItemStats>)>,
                        pool: Arc<std::sync::Mutex<Vec<Accumulator>>>,
                        failed: Arc<std::sync::Mutex<Option<Error>>>| {
        let mut acc = pool
            .lock()
            .ok()
            .and_then(|mut p| p.pop())
            .unwrap_or_default();
        // a panic in the analysis must not abort the process (rayon
        // aborts on a panicking spawned task): it becomes an error
        let mut stats = Vec::new();
        // position keys of this chunk's items sort after earlier chunks'
        acc.key = (index as u64) << 32;
        let outcome = catch_panic(|| {
            if let Some(p) = cx.pipeline.filter(|p| p.batches_documents()) {
                // the whole chunk's documents tagged and parsed together
                let mut docs: Vec<Doc> = work.texts().map(Doc::new).collect();
                p.annotate_many(&mut docs, cx.groups.syntax)?;
                for doc in &docs {
                    if per_item {
                        stats.push(acc.add_item(doc, &cx));
                    } else {
                        acc.add(doc, &cx);
                    }
                }
                return Ok(acc);
            }
            let mut doc = Doc::default();
            for text in work.texts() {
                doc.reset_from(text);
                #[cfg(test)]
                tests::maybe_panic(text);
                if per_item {
                    stats.push(add_doc_item(&mut acc, &mut doc, &cx)?);
                } else {
                    add_doc(&mut acc, &mut doc, &cx)?;
                }
            }
            Ok(acc)
        });
        let err = match outcome {
            Ok(Ok(acc)) => {
                if let Ok(mut p) = pool.lock() {
                    p.push(acc);
                }
                None
            }
            Ok(Err(e)) => Some(e),
            Err(m) => Some(Error::Other(format!("an analysis worker panicked: {m}"))),
        };
        if let Some(e) = err {
            if let Ok(mut f) = failed.lock() {
                f.get_or_insert(e);
            }
        }
        let _ = tx.send((index, stats));
    };
    // `inline`: on this thread (a corpus of one chunk never starts the
    // thread pool, which is most of a small run's time).
    let submit = |chunk: &mut TextChunk, in_flight: &mut usize, items: &mut u64, inline: bool| {
        let work = std::mem::take(chunk);
        *items += work.ends.len() as u64;
        let (tx, pool, failed) = (tx.clone(), pool.clone(), failed.clone());
        let index = chunks.replace(chunks.get() + 1);
        if inline {
            work_on(work, index, tx, pool, failed);
        } else {
            rayon::spawn(move || work_on(work, index, tx, pool, failed));
        }
        *in_flight += 1;
        collect(in_flight, MAX_IN_FLIGHT);
        pb.set_message(format!("{items} items"));
    };
    // items the reader yielded, the shard's and the others' (shard::Shard)
    let mut position = 0u64;
    let report: ReadReport =
        corpus::read_spec(spec, opts, Some(counter.clone()), &mut |item: Item| {
            position += 1;
            if shard.is_some_and(|s| !s.takes(position - 1)) {
                return Ok(());
            }
            chunk.push(item.text);
            if chunk.ends.len() >= CHUNK_ITEMS || chunk.buf.len() >= CHUNK_BYTES {
                submit(&mut chunk, &mut in_flight, &mut items, false);
            }
            Ok(())
        })
        .inspect_err(|_| collect(&mut in_flight, 0))?;
    if !chunk.ends.is_empty() {
        let only = chunks.get() == 0;
        submit(&mut chunk, &mut in_flight, &mut items, only);
    }
    collect(&mut in_flight, 0);
    let accs = std::mem::take(
        &mut *pool
            .lock()
            .map_err(|_| Error::Other("an analysis worker panicked".into()))?,
    );
    let total = accs.into_iter().fold(Accumulator::default(), |mut a, b| {
        a.merge(b);
        a
    });
    pb.finish_and_clear();
    if let Some(e) = failed.lock().ok().and_then(|mut f| f.take()) {
        return Err(e);
    }
    // an empty shard is fine, an empty corpus is not
    if position == 0 {
        let loc = Location::file(&spec.paths[0]).with_field(spec.field.as_deref());
        let why = if report.skipped > 0 {
            format!(
                "no items: all {} records were malformed and skipped",
                report.skipped
            )
        } else {
            "no items: the corpus is empty (or the field selects nothing)".to_string()
        };
        return Err(Error::input(loc, why));
    }
    if report.skipped > 0 && !quiet {
        eprintln!(
            "corplex: {}: skipped {} malformed record(s); first at {}",
            spec.name,
            report.skipped,
            report.skipped_at.first().map(String::as_str).unwrap_or("?")
        );
    }
    Ok(CorpusResult {
        summary: total.summary(&spec.name, &cx),
        skipped: report.skipped,
        skipped_at: report.skipped_at,
        accumulator: total,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The item text that makes a worker panic in tests.
    const PANIC_ITEM: &str = "corplex test: panic in this worker";

    /// Test-only hook: panic on [`PANIC_ITEM`].
    pub(super) fn maybe_panic(text: &str) {
        if text == PANIC_ITEM {
            panic!("injected test panic");
        }
    }

    fn analyze_lines(lines: &str) -> Result<CorpusResult> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("items.txt");
        std::fs::write(&path, lines).unwrap();
        let spec: CorpusSpec = path.to_string_lossy().parse().unwrap();
        let settings = Settings {
            groups: "lengths".parse().unwrap(),
            ..Settings::default()
        };
        analyze_spec(&spec, &ReadOptions::default(), &settings, true)
    }

    #[test]
    fn a_panicking_worker_is_an_error_not_an_abort() {
        let ok = analyze_lines("one two\nthree four five\n").unwrap();
        assert_eq!(ok.accumulator.items, 2);
        let err = analyze_lines(&format!("one two\n{PANIC_ITEM}\nthree\n")).unwrap_err();
        assert!(matches!(err, Error::Other(_)), "{err:?}");
        let msg = err.to_string();
        assert!(
            msg.contains("an analysis worker panicked: injected test panic"),
            "{msg}"
        );
        assert!(!msg.contains('\n'), "{msg}");
        // the process goes on: the next analysis works
        assert_eq!(analyze_lines("again\n").unwrap().accumulator.items, 1);
    }

    #[test]
    fn panic_messages_are_kept() {
        assert_eq!(catch_panic(|| 3), Ok(3));
        let e = catch_panic(|| -> u8 { panic!("boom {}", 7) }).unwrap_err();
        assert_eq!(e, "boom 7");
        let e = catch_panic(|| -> u8 { std::panic::panic_any(5u8) }).unwrap_err();
        assert_eq!(e, "(no message)");
    }
}
