//! `corplex._corplex`: the native half of the `corplex` Python package.
//!
//! A thin pyo3 layer over the corplex library, shaped like HF tokenizers'
//! bindings: every call gathers its texts while it holds the GIL (borrowing
//! Arrow buffers in place, or copying Python `str`s into one buffer), then
//! releases the GIL and runs the analysis on a rayon pool of `threads`
//! workers. Pools are rebuilt in a forked child (their threads do not
//! survive `fork`). The public API, its docstrings and its input
//! conversions are in `corplex/__init__.py`; errors are the CLI's one-line
//! messages, as `ValueError` for bad input and usage, `RuntimeError`
//! otherwise.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use rayon::prelude::*;

use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyString, PyTuple};

use corplex::analyze::output;
use corplex::analyze::shard::{analyze_shard, Shard};
use corplex::analyze::{accumulate, CorpusResult, Settings};
use corplex::corpus::{self, clean, CorpusSpec, Format, ReadOptions};
use corplex::metrics::entropy::{Base, Norm};
use corplex::metrics::extended::ExtOptions;
use corplex::metrics::{Accumulator, Groups};
use corplex::report::profile::{Profile, Shards};
use corplex::report::shards::{corpus_result, profile_spec, profile_texts, TEXTS_READER};
use corplex::syntax::PipelineChoice;
use corplex::Error;

/// A corplex error as a Python exception: bad input and usage errors (exit
/// status 2 in the CLI) are `ValueError`, anything else `RuntimeError`;
/// the message is what the CLI prints after `corplex: error: `.
fn py_err(e: Error) -> PyErr {
    match e.exit_code() {
        2 => PyValueError::new_err(e.to_string()),
        _ => PyRuntimeError::new_err(e.to_string()),
    }
}

/// Analysis and reader options, passed from Python as one dict (keys as in
/// `corplex/__init__.py`).
#[derive(FromPyObject)]
#[pyo3(from_item_all)]
struct Opts {
    metrics: String,
    syntax: String,
    tree_style: String,
    entropy_base: String,
    entropy_norm: String,
    types_at: u64,
    pairs_max: usize,
    seed: u64,
    threads: Option<usize>,
    format: Option<String>,
    role: String,
    steps_text: String,
    skip_bad: bool,
    max_record_bytes: usize,
    per: String,
}

impl Opts {
    fn settings(&self) -> corplex::Result<Settings> {
        // `fast` is the built-in perceptron tagger and parser; `accurate`
        // the MiniLM pipeline of the models folder (a build with the
        // `transformer` feature; without it, the CLI's usage error)
        let pipeline = match self.syntax.as_str() {
            "fast" => PipelineChoice::Perceptron,
            "accurate" => PipelineChoice::Accurate(corplex::syntax::accurate::model_dir(None)),
            s => s.parse()?,
        };
        Ok(Settings {
            groups: self.metrics.parse::<Groups>()?,
            tree_style: self.tree_style.parse()?,
            entropy_base: self.entropy_base.parse()?,
            entropy_norm: self.entropy_norm.parse()?,
            vocabulary: false,
            pipeline,
            extended: ExtOptions {
                types_at: self.types_at,
                pairs_max: self.pairs_max,
                seed: self.seed,
            },
        })
    }

    fn read_options(&self) -> corplex::Result<ReadOptions> {
        Ok(ReadOptions {
            format: self
                .format
                .as_deref()
                .map(str::parse::<Format>)
                .transpose()?,
            role: self.role.parse()?,
            steps_text: self.steps_text.parse()?,
            skip_bad: self.skip_bad,
            max_record_bytes: self.max_record_bytes,
            per: self.per.parse()?,
        })
    }

    fn base_norm(&self) -> corplex::Result<(Base, Norm)> {
        Ok((self.entropy_base.parse()?, self.entropy_norm.parse()?))
    }
}

// ---------------------------------------------------------------- pools

/// The rayon pools of this process, by thread count, and the process they
/// were built in.
struct Pools {
    pid: u32,
    pools: Vec<(usize, Arc<rayon::ThreadPool>)>,
}

static POOLS: Mutex<Pools> = Mutex::new(Pools {
    pid: 0,
    pools: Vec::new(),
});

/// The pool of `n` workers, built on first use. After `fork` the child has
/// the parent's pools but none of their threads: they are leaked (dropping
/// one would signal threads that do not exist) and new ones are built, so
/// corplex works in a forked worker whether or not the parent used it.
fn pool(n: usize) -> PyResult<Arc<rayon::ThreadPool>> {
    let mut held = POOLS.lock().unwrap_or_else(|e| e.into_inner());
    let pid = std::process::id();
    if held.pid != pid {
        std::mem::forget(std::mem::take(&mut held.pools));
        held.pid = pid;
    }
    if let Some((_, p)) = held.pools.iter().find(|(k, _)| *k == n) {
        return Ok(p.clone());
    }
    let p = rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .thread_name(|i| format!("corplex-{i}"))
        .build()
        .map_err(|e| PyRuntimeError::new_err(format!("cannot start {n} threads: {e}")))?;
    let p = Arc::new(p);
    held.pools.push((n, p.clone()));
    Ok(p)
}

/// Worker threads: `threads`, else every core this process may use.
fn workers(threads: Option<usize>) -> PyResult<usize> {
    match threads {
        Some(0) => Err(PyValueError::new_err("threads must be at least 1")),
        Some(n) => Ok(n),
        None => Ok(std::thread::available_parallelism().map_or(1, |n| n.get())),
    }
}

/// Run `f` without the GIL on the pool of `threads` workers (plus one for
/// a reader when `reader`: a file's reader blocks one pool thread while
/// the others analyse its chunks, as the CLI's main thread does).
fn run<T, F>(py: Python<'_>, threads: Option<usize>, reader: bool, f: F) -> PyResult<T>
where
    T: Send,
    F: FnOnce() -> corplex::Result<T> + Send,
{
    let n = workers(threads)? + usize::from(reader);
    let p = pool(n)?;
    py.detach(|| p.install(f)).map_err(py_err)
}

// ---------------------------------------------------------------- texts

/// One chunk of an Arrow string array, described from Python:
/// `(kind, offset, length, buffers)` with `kind` one of `string`,
/// `large_string`, `string_view` and `buffers` the array's
/// `pyarrow.Buffer`s (or `None` for an absent validity bitmap). The
/// buffers are kept alive by this value while their memory is borrowed.
struct ArrowChunk<'py> {
    kind: String,
    offset: usize,
    length: usize,
    buffers: Vec<Option<(usize, usize)>>,
    _keep: Vec<Option<Bound<'py, PyAny>>>,
}

impl<'py> FromPyObject<'_, 'py> for ArrowChunk<'py> {
    type Error = PyErr;

    fn extract(obj: Borrowed<'_, 'py, PyAny>) -> PyResult<Self> {
        let (kind, offset, length, bufs): (String, usize, usize, Vec<Option<Bound<'py, PyAny>>>) =
            obj.extract()?;
        let buffers = bufs
            .iter()
            .map(|b| {
                b.as_ref()
                    .map(|b| -> PyResult<(usize, usize)> {
                        Ok((
                            b.getattr("address")?.extract()?,
                            b.getattr("size")?.extract()?,
                        ))
                    })
                    .transpose()
            })
            .collect::<PyResult<_>>()?;
        Ok(ArrowChunk {
            kind,
            offset,
            length,
            buffers,
            _keep: bufs,
        })
    }
}

impl ArrowChunk<'_> {
    /// Buffer `i` as bytes (empty when absent).
    fn bytes(&self, i: usize) -> &[u8] {
        match self.buffers.get(i).copied().flatten() {
            // SAFETY: the address and size are a live pyarrow.Buffer's
            // (held in `_keep` for as long as `self` is borrowed), and
            // Arrow buffers are immutable.
            Some((addr, size)) if size > 0 && addr != 0 => unsafe {
                std::slice::from_raw_parts(addr as *const u8, size)
            },
            _ => &[],
        }
    }

    /// Whether item `i` is null (its bit in the validity bitmap is 0).
    fn is_null(&self, i: usize) -> bool {
        let bit = self.offset + i;
        self.bytes(0)
            .get(bit / 8)
            .is_some_and(|b| b & (1 << (bit % 8)) == 0)
    }

    /// Item `i`'s bytes (`first` is its position in the whole input, for
    /// errors).
    fn item(&self, i: usize, position: usize) -> PyResult<&[u8]> {
        let bad = |what: &str| {
            PyValueError::new_err(format!(
                "texts[{position}]: malformed Arrow {} array: {what}",
                self.kind
            ))
        };
        let j = self.offset + i;
        match self.kind.as_str() {
            "string" | "large_string" => {
                let w = if self.kind == "string" { 4 } else { 8 };
                let offs = self.bytes(1);
                let at = |k: usize| -> PyResult<usize> {
                    let b = offs.get(k * w..k * w + w).ok_or_else(|| bad("offsets"))?;
                    let v = if w == 4 {
                        i32::from_le_bytes(b.try_into().expect("4 bytes")) as i64
                    } else {
                        i64::from_le_bytes(b.try_into().expect("8 bytes"))
                    };
                    usize::try_from(v).map_err(|_| bad("negative offset"))
                };
                let (s, e) = (at(j)?, at(j + 1)?);
                self.bytes(2)
                    .get(s..e)
                    .ok_or_else(|| bad("offsets past the data"))
            }
            "string_view" => {
                let views = self.bytes(1);
                let v = views.get(j * 16..j * 16 + 16).ok_or_else(|| bad("views"))?;
                let u = |k: usize| u32::from_le_bytes(v[k..k + 4].try_into().expect("4 bytes"));
                let len = u(0) as usize;
                if len <= 12 {
                    return Ok(&v[4..4 + len]);
                }
                let (buf, off) = (u(8) as usize, u(12) as usize);
                self.bytes(2 + buf)
                    .get(off..off + len)
                    .ok_or_else(|| bad("view past its data buffer"))
            }
            k => Err(PyValueError::new_err(format!(
                "texts: Arrow type `{k}` is not a string type"
            ))),
        }
    }
}

/// Where the texts of a call are: Arrow chunks, or a Python iterable.
enum Source<'py> {
    Arrow(Vec<ArrowChunk<'py>>),
    Iter(Bound<'py, PyAny>),
}

/// Python `str`s copied into one buffer (a Python string cannot be read
/// without the GIL).
#[derive(Default)]
struct Copied {
    buf: String,
    ends: Vec<usize>,
}

/// The items of `source`: each text trimmed as the readers trim
/// ([`clean`]), empty ones dropped (they take no position). `copied` holds
/// the copies of Python strings.
fn items<'a>(source: &'a Source<'_>, copied: &'a mut Copied) -> PyResult<Vec<&'a str>> {
    let mut out = Vec::new();
    match source {
        Source::Arrow(chunks) => {
            let mut position = 0usize;
            for c in chunks {
                for i in 0..c.length {
                    if c.is_null(i) {
                        return Err(PyValueError::new_err(format!(
                            "texts[{position}]: null, not a string (drop the nulls first)"
                        )));
                    }
                    let b = c.item(i, position)?;
                    let s = std::str::from_utf8(b).map_err(|e| {
                        PyValueError::new_err(format!("texts[{position}]: not UTF-8: {e}"))
                    })?;
                    out.extend(clean(s));
                    position += 1;
                }
            }
        }
        Source::Iter(obj) => {
            let it = obj.try_iter().map_err(|_| {
                PyTypeError::new_err(format!(
                    "texts: {} is not iterable (expected str items, a pyarrow string array, or a pandas/polars string Series)",
                    obj.get_type().name().map(|n| n.to_string()).unwrap_or_default()
                ))
            })?;
            for (position, x) in it.enumerate() {
                let x = x?;
                let s = x.cast::<PyString>().map_err(|_| {
                    let t = x
                        .get_type()
                        .name()
                        .map(|n| n.to_string())
                        .unwrap_or_default();
                    PyValueError::new_err(format!("texts[{position}]: {t}, not a string"))
                })?;
                copied.buf.push_str(&s.to_cow()?);
                copied.ends.push(copied.buf.len());
            }
            let starts = std::iter::once(0).chain(copied.ends.iter().copied());
            out.extend(
                starts
                    .zip(&copied.ends)
                    .filter_map(|(s, &e)| clean(&copied.buf[s..e])),
            );
        }
    }
    Ok(out)
}

fn source<'py>(texts: &Bound<'py, PyAny>, arrow: bool) -> PyResult<Source<'py>> {
    Ok(if arrow {
        Source::Arrow(texts.extract()?)
    } else {
        Source::Iter(texts.clone())
    })
}

fn no_items(name: &str) -> Error {
    Error::Usage(format!("{name}: no items: every text is empty"))
}

fn parse_shard(shard: Option<&str>) -> PyResult<Option<Shard>> {
    shard
        .map(|s| s.parse::<Shard>())
        .transpose()
        .map_err(py_err)
}

fn spec_of(spec: &str) -> PyResult<CorpusSpec> {
    spec.parse().map_err(py_err)
}

/// The JSON of one corpus of `analyze --json`.
fn corpus_json(r: &CorpusResult) -> String {
    serde_json::to_string(r).expect("serializable")
}

// ---------------------------------------------------------------- functions

/// The metrics of `texts` as one corpus named `name`: the JSON of one
/// corpus of `corplex analyze --json`. `arrow`: `texts` is a list of Arrow
/// chunks (see `ArrowChunk`), else an iterable of `str`.
#[pyfunction]
fn analyze_texts(
    py: Python<'_>,
    texts: &Bound<'_, PyAny>,
    arrow: bool,
    name: &str,
    opts: Opts,
) -> PyResult<String> {
    let settings = opts.settings().map_err(py_err)?;
    let src = source(texts, arrow)?;
    let mut copied = Copied::default();
    let items = items(&src, &mut copied)?;
    if items.is_empty() {
        return Err(py_err(no_items(name)));
    }
    run(py, opts.threads, false, || {
        let cx = settings.context()?;
        let acc = accumulate(items.par_iter().copied(), &cx)?;
        Ok(corpus_json(&CorpusResult {
            summary: acc.summary(name, &cx),
            skipped: 0,
            skipped_at: Vec::new(),
            accumulator: Accumulator::default(),
        }))
    })
}

/// The profile of `texts` (or of shard `I/N` of them) as one corpus `name`.
#[pyfunction]
#[pyo3(signature = (texts, arrow, name, opts, shard=None))]
fn profile_of_texts(
    py: Python<'_>,
    texts: &Bound<'_, PyAny>,
    arrow: bool,
    name: &str,
    opts: Opts,
    shard: Option<&str>,
) -> PyResult<PyProfile> {
    let settings = opts.settings().map_err(py_err)?;
    let shard = parse_shard(shard)?;
    let src = source(texts, arrow)?;
    let mut copied = Copied::default();
    let items = items(&src, &mut copied)?;
    let inner = run(py, opts.threads, false, || {
        profile_texts(items.iter().copied(), name, &settings, shard)
    })?;
    Ok(PyProfile { inner })
}

/// `corplex analyze SPEC [--shard I/N] --json`: the JSON of its corpus.
#[pyfunction]
#[pyo3(signature = (spec, opts, shard=None))]
fn analyze_file(py: Python<'_>, spec: &str, opts: Opts, shard: Option<&str>) -> PyResult<String> {
    let spec = spec_of(spec)?;
    let settings = opts.settings().map_err(py_err)?;
    let read = opts.read_options().map_err(py_err)?;
    let shard = parse_shard(shard)?;
    run(py, opts.threads, true, || {
        analyze_shard(&spec, &read, &settings, shard, true).map(|r| corpus_json(&r))
    })
}

/// `corplex analyze SPEC [--shard I/N] --profile-out FILE`: the profile.
#[pyfunction]
#[pyo3(signature = (spec, opts, shard=None))]
fn profile_file(
    py: Python<'_>,
    spec: &str,
    opts: Opts,
    shard: Option<&str>,
) -> PyResult<PyProfile> {
    let spec = spec_of(spec)?;
    let settings = opts.settings().map_err(py_err)?;
    let read = opts.read_options().map_err(py_err)?;
    let shard = parse_shard(shard)?;
    let inner = run(py, opts.threads, true, || {
        profile_spec(&spec, &read, &settings, shard, true)
    })?;
    Ok(PyProfile { inner })
}

/// The items a reader yields for `spec` (trimmed, non-empty, in order).
#[pyfunction]
fn read_texts(py: Python<'_>, spec: &str, opts: Opts) -> PyResult<Vec<String>> {
    let spec = spec_of(spec)?;
    let read = opts.read_options().map_err(py_err)?;
    py.detach(|| {
        let mut out = Vec::new();
        corpus::read_spec(&spec, &read, None, &mut |item| {
            out.push(item.text.to_string());
            Ok(())
        })?;
        Ok(out)
    })
    .map_err(py_err)
}

/// The corpus name of `spec` (its `NAME=`, else the first file's stem).
#[pyfunction]
fn spec_name(spec: &str) -> PyResult<String> {
    Ok(spec_of(spec)?.name)
}

fn results(profiles: &[PyRef<'_, PyProfile>], opts: &Opts) -> PyResult<Vec<CorpusResult>> {
    let (base, norm) = opts.base_norm().map_err(py_err)?;
    Ok(profiles
        .iter()
        .map(|p| corpus_result(&p.inner, base, norm))
        .collect())
}

/// `metrics.json` of the corpora of `profiles` (what `analyze` and `merge`
/// write).
#[pyfunction]
fn metrics_json(profiles: Vec<PyRef<'_, PyProfile>>, opts: Opts) -> PyResult<String> {
    Ok(output::json(&results(&profiles, &opts)?))
}

/// Write `metrics.csv`, `metrics.json` and `metrics.md` of `profiles` into
/// `dir` (as `analyze --out DIR` does).
#[pyfunction]
fn write_metrics(dir: PathBuf, profiles: Vec<PyRef<'_, PyProfile>>, opts: Opts) -> PyResult<()> {
    let r = results(&profiles, &opts)?;
    std::fs::create_dir_all(&dir).map_err(|e| py_err(Error::io(&dir, e)))?;
    output::write_all(&dir, &r).map_err(py_err)
}

// ---------------------------------------------------------------- Profile

/// A corpus profile: the counts from which every metric is recomputed, in
/// the format of `corplex report`'s `profiles/<id>.json` (format 2).
/// Profiles of disjoint parts of one corpus merge exactly.
#[pyclass(module = "corplex", name = "Profile", frozen, eq)]
#[derive(Clone, PartialEq)]
struct PyProfile {
    inner: Profile,
}

/// Merge `b` into a copy of `a`. Profiles of texts in memory made without
/// `shard` are parts of one corpus: any two such merge (each text counted
/// once is the caller's promise). Shard profiles (files, or texts with
/// `shard`) merge as `corplex merge` merges them: disjoint shards of one
/// corpus, checked.
fn merge(a: &Profile, b: &Profile) -> corplex::Result<Profile> {
    let texts = a.reader == TEXTS_READER && b.reader == TEXTS_READER;
    if texts && a.shards.is_none() && b.shards.is_none() {
        let part = |p: &Profile, i: u32| Profile {
            shards: Some(Shards {
                count: 2,
                indices: vec![i],
            }),
            ..p.clone()
        };
        let mut m = part(a, 0);
        m.merge(&part(b, 1))?;
        return Ok(m);
    }
    if texts && (a.shards.is_none() != b.shards.is_none()) {
        return Err(Error::Usage(
            "cannot merge profiles: field `shards`: a profile of texts made with `shard` merges only with other shards, one made without only with other parts".into(),
        ));
    }
    let mut m = a.clone();
    m.merge(b)?;
    Ok(m)
}

#[pymethods]
impl PyProfile {
    /// The merge of this profile and `other` (a new profile; both are left
    /// as they are).
    fn merge(&self, other: &PyProfile) -> PyResult<PyProfile> {
        merge(&self.inner, &other.inner)
            .map(|inner| PyProfile { inner })
            .map_err(py_err)
    }

    fn __add__(&self, other: &Bound<'_, PyAny>) -> PyResult<PyProfile> {
        let other = other.extract::<PyRef<'_, PyProfile>>()?;
        self.merge(&other)
    }

    /// `0 + p` is `p`, so `sum(profiles)` works.
    fn __radd__(&self, other: &Bound<'_, PyAny>) -> PyResult<PyProfile> {
        if other.extract::<i64>().is_ok_and(|v| v == 0) {
            return Ok(self.clone());
        }
        let other = other.extract::<PyRef<'_, PyProfile>>()?;
        other.merge(self)
    }

    /// The profile as JSON (pretty, deterministic; `profiles/<id>.json`).
    fn to_json(&self) -> String {
        self.inner.to_json()
    }

    /// A profile from its JSON; `ValueError` naming the line or field.
    #[staticmethod]
    fn from_json(s: &str) -> PyResult<PyProfile> {
        Profile::from_json(s)
            .map(|inner| PyProfile { inner })
            .map_err(py_err)
    }

    /// The metrics recomputed from the profile: the dict of one corpus of
    /// `analyze --json` (the five groups a profile holds), with the
    /// entropy `entropy_base` (`"2"`, `"e"`) and `entropy_norm`
    /// (`"family"`, `"all"`).
    #[pyo3(signature = (entropy_base="2", entropy_norm="family"))]
    fn metrics<'py>(
        &self,
        py: Python<'py>,
        entropy_base: &str,
        entropy_norm: &str,
    ) -> PyResult<Bound<'py, PyAny>> {
        let base: Base = entropy_base.parse().map_err(py_err)?;
        let norm: Norm = entropy_norm.parse().map_err(py_err)?;
        let s = corpus_json(&corpus_result(&self.inner, base, norm));
        py.import("json")?.call_method1("loads", (s,))
    }

    /// The corpus id.
    #[getter]
    fn id(&self) -> &str {
        &self.inner.id
    }

    /// Items counted.
    #[getter]
    fn items(&self) -> u64 {
        self.inner.items
    }

    /// `(N, [indices])` for shard profiles, `None` for a whole corpus.
    #[getter]
    fn shards(&self) -> Option<(u32, Vec<u32>)> {
        self.inner
            .shards
            .as_ref()
            .map(|s| (s.count, s.indices.clone()))
    }

    /// Whether every shard is in (always, for parts of texts).
    #[getter]
    fn complete(&self) -> bool {
        self.inner.is_complete()
    }

    /// Pickle as JSON (Ray and multiprocessing send profiles this way).
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let from = slf.get_type().getattr("from_json")?;
        let args = PyTuple::new(py, [slf.get().inner.to_json()])?;
        PyTuple::new(py, [from, args.into_any()])
    }

    fn __repr__(&self) -> String {
        let shards = match &self.inner.shards {
            Some(s) => format!("{:?} of {}", s.indices, s.count),
            None => "None".into(),
        };
        format!(
            "Profile(id={:?}, items={}, shards={shards})",
            self.inner.id, self.inner.items
        )
    }
}

/// The native module.
#[pymodule]
fn _corplex(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyProfile>()?;
    m.add_function(wrap_pyfunction!(analyze_texts, m)?)?;
    m.add_function(wrap_pyfunction!(profile_of_texts, m)?)?;
    m.add_function(wrap_pyfunction!(analyze_file, m)?)?;
    m.add_function(wrap_pyfunction!(profile_file, m)?)?;
    m.add_function(wrap_pyfunction!(read_texts, m)?)?;
    m.add_function(wrap_pyfunction!(spec_name, m)?)?;
    m.add_function(wrap_pyfunction!(metrics_json, m)?)?;
    m.add_function(wrap_pyfunction!(write_metrics, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
