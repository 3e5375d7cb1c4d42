//! `corplex serve`: an OpenAI-compatible endpoint over a planner, and
//! `corplex serve-bench`, a load generator for it.
//!
//! `POST /v1/completions` and `POST /v1/chat/completions` answer in the
//! OpenAI schema; `GET /health` reports the queue; `GET /v1/models` lists the
//! model. The HTTP/1.1 layer is std only: one thread per connection
//! (keep-alive; at most `max_connections`, more get 503), each response
//! written in one piece. Connections check requests (body size → 413,
//! `max_tokens` and context length → 400, a full queue → 503) and queue
//! them; one batcher thread gathers queued requests for up to `batch_wait`
//! or `max_batch` prompts, calls [`Generator::generate`] once per batch (per
//! distinct sampling setting) and hands each request its completions.
//! [`Server::shutdown`] (and SIGINT/SIGTERM in [`Server::run_until_signal`])
//! stops taking connections, answers the requests already read and returns.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError, SyncSender, TryRecvError, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use clap::Args;
use serde_json::{json, Value};

use crate::cost::{prompt_text, SOS};
use crate::error::{Error, Result};
use crate::lm::{FinishReason, Generation, Generator, Sampling};

/// Limits and batching of the server.
#[derive(Debug, Clone)]
pub struct ServeConfig {
    /// Address to bind (`127.0.0.1:8080`; port 0 picks a free one).
    pub addr: String,
    /// The model name reported in responses.
    pub model_name: String,
    /// Most open connections (one thread each; more get 503).
    pub max_connections: usize,
    /// Most prompts per generator call.
    pub max_batch: usize,
    /// How long the batcher waits for more requests once it has one.
    pub batch_wait: Duration,
    /// Requests queued for the generator before new ones get 503.
    pub max_queue: usize,
    /// Largest request body, in bytes (larger: 413).
    pub max_body_bytes: usize,
    /// Largest `max_tokens` a request may ask for (larger: 400).
    pub max_tokens_limit: usize,
    /// `max_tokens` when a request gives none.
    pub default_max_tokens: usize,
    /// Grounded decoding when a request does not say (`"grounded": bool`).
    pub grounded: bool,
}

impl Default for ServeConfig {
    fn default() -> Self {
        ServeConfig {
            addr: "127.0.0.1:8080".into(),
            model_name: "corplex-planner".into(),
            max_connections: 64,
            max_batch: 16,
            batch_wait: Duration::from_millis(2),
            max_queue: 256,
            max_body_bytes: 64 * 1024,
            max_tokens_limit: 1024,
            default_max_tokens: 256,
            grounded: false,
        }
    }
}

/// Counters `/health` reports.
#[derive(Debug, Default)]
pub struct Stats {
    /// Requests waiting for the batcher.
    pub queued: AtomicUsize,
    /// Requests the batcher is generating for.
    pub in_flight: AtomicUsize,
    /// Generator calls so far.
    pub batches: AtomicU64,
    /// Most prompts in one generator call so far.
    pub largest_batch: AtomicUsize,
    /// Completion requests answered with 200.
    pub completed: AtomicU64,
    /// Requests answered with an error status.
    pub rejected: AtomicU64,
}

struct Job {
    prompts: Vec<String>,
    sampling: Sampling,
    reply: mpsc::Sender<std::result::Result<Vec<Generation>, String>>,
}

struct Ctx {
    cfg: ServeConfig,
    gen: Arc<dyn Generator>,
    stats: Arc<Stats>,
    queue: SyncSender<Job>,
    next_id: AtomicU64,
    stop: Arc<AtomicBool>,
    connections: AtomicUsize,
}

/// A running server.
pub struct Server {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    acceptor: Option<JoinHandle<()>>,
    connections: Arc<Mutex<Vec<JoinHandle<()>>>>,
    batcher: Option<JoinHandle<()>>,
    stats: Arc<Stats>,
}

impl Server {
    /// Bind and start the acceptor and the batcher.
    pub fn start(gen: Arc<dyn Generator>, cfg: ServeConfig) -> Result<Server> {
        let listener = std::net::TcpListener::bind(&cfg.addr)
            .map_err(|e| Error::Usage(format!("cannot listen on {}: {e}", cfg.addr)))?;
        let addr = listener
            .local_addr()
            .map_err(|e| Error::Other(format!("no local address: {e}")))?;
        let stats = Arc::new(Stats::default());
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = mpsc::sync_channel::<Job>(cfg.max_queue.max(1));
        let batcher = {
            let gen = Arc::clone(&gen);
            let stats = Arc::clone(&stats);
            let (max_batch, wait) = (cfg.max_batch.max(1), cfg.batch_wait);
            std::thread::Builder::new()
                .name("serve-batcher".into())
                .spawn(move || batch_loop(rx, gen.as_ref(), &stats, max_batch, wait))
                .map_err(|e| Error::Other(format!("cannot start the batcher: {e}")))?
        };
        let ctx = Arc::new(Ctx {
            cfg,
            gen,
            stats: Arc::clone(&stats),
            queue: tx,
            next_id: AtomicU64::new(1),
            stop: Arc::clone(&stop),
            connections: AtomicUsize::new(0),
        });
        let connections: Arc<Mutex<Vec<JoinHandle<()>>>> = Arc::default();
        let acceptor = {
            let conns = Arc::clone(&connections);
            std::thread::Builder::new()
                .name("serve-accept".into())
                .spawn(move || accept_loop(listener, ctx, conns))
                .map_err(|e| Error::Other(format!("cannot start the acceptor: {e}")))?
        };
        Ok(Server {
            addr,
            stop,
            acceptor: Some(acceptor),
            connections,
            batcher: Some(batcher),
            stats,
        })
    }

    /// The bound address.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The counters `/health` reports.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// Stop taking connections and requests, answer the requests already
    /// read, and return when every thread has ended (the listening socket is
    /// closed).
    pub fn shutdown(mut self) {
        self.stop.store(true, Ordering::SeqCst);
        // Wake the acceptor blocked in accept().
        let _ = TcpStream::connect_timeout(&self.addr, Duration::from_secs(1));
        if let Some(a) = self.acceptor.take() {
            let _ = a.join();
        }
        let conns: Vec<JoinHandle<()>> =
            std::mem::take(&mut *self.connections.lock().expect("connections"));
        for c in conns {
            let _ = c.join();
        }
        // The connections held the queue's senders: the batcher ends once it
        // has answered every queued job.
        if let Some(b) = self.batcher.take() {
            let _ = b.join();
        }
    }

    /// Serve until SIGINT or SIGTERM, then shut down gracefully.
    pub fn run_until_signal(self) -> Result<()> {
        let flag = Arc::new(AtomicBool::new(false));
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            signal_hook::flag::register(sig, Arc::clone(&flag))
                .map_err(|e| Error::Other(format!("cannot handle signal {sig}: {e}")))?;
        }
        while !flag.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(50));
        }
        eprintln!(
            "corplex: shutting down ({} queued, {} in flight)",
            self.stats.queued.load(Ordering::SeqCst),
            self.stats.in_flight.load(Ordering::SeqCst)
        );
        self.shutdown();
        eprintln!("corplex: shut down");
        Ok(())
    }
}

fn accept_loop(
    listener: std::net::TcpListener,
    ctx: Arc<Ctx>,
    conns: Arc<Mutex<Vec<JoinHandle<()>>>>,
) {
    for stream in listener.incoming() {
        if ctx.stop.load(Ordering::SeqCst) {
            break;
        }
        let Ok(stream) = stream else { continue };
        let _ = stream.set_nodelay(true);
        let mut list = conns.lock().expect("connections");
        list.retain(|h| !h.is_finished());
        if ctx.connections.load(Ordering::SeqCst) >= ctx.cfg.max_connections.max(1) {
            drop(list);
            ctx.stats.rejected.fetch_add(1, Ordering::SeqCst);
            let body = error_body("overloaded", None, "too many open connections; retry later");
            // Take the request off the socket (briefly) so that the close
            // after the answer is a clean one, not a reset.
            let _ = stream.set_read_timeout(Some(Duration::from_millis(50)));
            let mut buf = [0u8; 16 * 1024];
            let _ = (&stream).read(&mut buf);
            let _ = write_response(&stream, 503, &body, true);
            let _ = stream.shutdown(std::net::Shutdown::Write);
            let _ = (&stream).read(&mut buf);
            continue;
        }
        ctx.connections.fetch_add(1, Ordering::SeqCst);
        let c = Arc::clone(&ctx);
        match std::thread::Builder::new()
            .name("serve-conn".into())
            .spawn(move || {
                connection(stream, &c);
                c.connections.fetch_sub(1, Ordering::SeqCst);
            }) {
            Ok(h) => list.push(h),
            Err(_) => {
                ctx.connections.fetch_sub(1, Ordering::SeqCst);
            }
        }
    }
    // Dropping the listener closes the socket.
}

/// The idle poll of a keep-alive connection (to notice a shutdown).
const IDLE_TICK: Duration = Duration::from_millis(100);
/// A keep-alive connection idle this long is closed.
const IDLE_LIMIT: Duration = Duration::from_secs(60);
/// Longest request head.
const MAX_HEAD: usize = 16 * 1024;

fn reason_phrase(status: u16) -> &'static str {
    match status {
        100 => "Continue",
        200 => "OK",
        400 => "Bad Request",
        404 => "Not Found",
        405 => "Method Not Allowed",
        408 => "Request Timeout",
        411 => "Length Required",
        413 => "Payload Too Large",
        431 => "Request Header Fields Too Large",
        500 => "Internal Server Error",
        503 => "Service Unavailable",
        _ => "Unknown",
    }
}

fn error_body(kind: &str, param: Option<&str>, message: &str) -> Value {
    json!({"error": {"message": message, "type": kind, "param": param, "code": null}})
}

/// Head and body in one write.
fn write_response(
    mut s: &TcpStream,
    status: u16,
    body: &Value,
    close: bool,
) -> std::io::Result<()> {
    let b = body.to_string();
    let mut out = format!(
        "HTTP/1.1 {status} {}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: {}\r\n\r\n",
        reason_phrase(status),
        b.len(),
        if close { "close" } else { "keep-alive" }
    );
    out.push_str(&b);
    s.write_all(out.as_bytes())?;
    s.flush()
}

/// Serve one connection: requests in order, keep-alive unless the client
/// asks to close, until the client leaves, the connection idles past
/// [`IDLE_LIMIT`] or the server stops.
fn connection(stream: TcpStream, ctx: &Ctx) {
    let Ok(read_half) = stream.try_clone() else {
        return;
    };
    let mut r = BufReader::new(read_half);
    loop {
        // The head, polled so that an idle connection notices a shutdown.
        let _ = stream.set_read_timeout(Some(IDLE_TICK));
        let mut head: Vec<u8> = Vec::new();
        let mut idle = Duration::ZERO;
        loop {
            match r.read_until(b'\n', &mut head) {
                Ok(0) => return,
                Ok(_) => {
                    if head == b"\r\n" || head == b"\n" {
                        head.clear(); // stray blank line between requests
                        continue;
                    }
                    if head.ends_with(b"\r\n\r\n") || head.ends_with(b"\n\n") {
                        break;
                    }
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    if head.is_empty() {
                        idle += IDLE_TICK;
                        if ctx.stop.load(Ordering::SeqCst) || idle >= IDLE_LIMIT {
                            return;
                        }
                    } else if idle >= IDLE_LIMIT {
                        return;
                    } else {
                        idle += IDLE_TICK;
                    }
                }
                Err(_) => return,
            }
            if head.len() > MAX_HEAD {
                let body = error_body("invalid_request_error", None, "request head too large");
                let _ = write_response(&stream, 431, &body, true);
                return;
            }
        }
        let _ = stream.set_read_timeout(Some(Duration::from_secs(30)));
        let text = String::from_utf8_lossy(&head);
        let mut lines = text.lines();
        let request_line = lines.next().unwrap_or("");
        let mut parts = request_line.split_whitespace();
        let (method, target, version) = (
            parts.next().unwrap_or("").to_string(),
            parts.next().unwrap_or("").to_string(),
            parts.next().unwrap_or("").to_string(),
        );
        if method.is_empty() || !target.starts_with('/') || !version.starts_with("HTTP/1.") {
            let body = error_body("invalid_request_error", None, "malformed request line");
            let _ = write_response(&stream, 400, &body, true);
            return;
        }
        let (mut length, mut chunked, mut expect) = (None, false, false);
        let mut close = version == "HTTP/1.0";
        for l in lines {
            let Some((k, v)) = l.split_once(':') else {
                continue;
            };
            let (k, v) = (k.trim().to_ascii_lowercase(), v.trim().to_ascii_lowercase());
            match k.as_str() {
                "content-length" => length = v.parse::<usize>().ok().or(Some(usize::MAX)),
                "transfer-encoding" => chunked = v != "identity",
                "connection" => close = v.contains("close") || (close && !v.contains("keep-alive")),
                "expect" => expect = v.contains("100-continue"),
                _ => {}
            }
        }
        let limit = ctx.cfg.max_body_bytes;
        let reject = |status: u16, msg: String| {
            ctx.stats.rejected.fetch_add(1, Ordering::SeqCst);
            let _ = write_response(
                &stream,
                status,
                &error_body("invalid_request_error", None, &msg),
                true,
            );
        };
        if chunked {
            return reject(
                411,
                "chunked request bodies are not supported; send Content-Length".into(),
            );
        }
        let n = length.unwrap_or(0);
        if n > limit {
            // Read the refused body away first (when the client is sending
            // it and it is not huge), so that closing does not reset the
            // connection before the client reads the answer.
            if !expect && n <= 16 << 20 {
                let _ = std::io::copy(&mut (&mut r).take(n as u64), &mut std::io::sink());
            }
            return reject(413, format!("request body larger than {limit} bytes"));
        }
        if expect && n > 0 {
            let mut s = &stream;
            if s.write_all(b"HTTP/1.1 100 Continue\r\n\r\n").is_err() {
                return;
            }
        }
        let mut body = vec![0u8; n];
        if r.read_exact(&mut body).is_err() {
            return;
        }
        let path = target.split('?').next().unwrap_or("").to_string();
        let (status, v) = route(&method, &path, &body, ctx);
        let close = close || ctx.stop.load(Ordering::SeqCst);
        if write_response(&stream, status, &v, close).is_err() || close {
            return;
        }
    }
}

fn batch_loop(
    rx: mpsc::Receiver<Job>,
    gen: &dyn Generator,
    stats: &Stats,
    max_batch: usize,
    wait: Duration,
) {
    let take = |j: Job, jobs: &mut Vec<Job>, n: &mut usize| {
        stats.queued.fetch_sub(1, Ordering::SeqCst);
        stats.in_flight.fetch_add(1, Ordering::SeqCst);
        *n += j.prompts.len();
        jobs.push(j);
    };
    while let Ok(first) = rx.recv() {
        let mut jobs = Vec::new();
        let mut n = 0;
        take(first, &mut jobs, &mut n);
        let deadline = Instant::now() + wait;
        while n < max_batch {
            match rx.try_recv() {
                Ok(j) => {
                    take(j, &mut jobs, &mut n);
                    continue;
                }
                Err(TryRecvError::Disconnected) => break,
                Err(TryRecvError::Empty) => {}
            }
            let now = Instant::now();
            if now >= deadline {
                break;
            }
            match rx.recv_timeout(deadline - now) {
                Ok(j) => take(j, &mut jobs, &mut n),
                Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => break,
            }
        }
        // One generator call per distinct sampling setting.
        while !jobs.is_empty() {
            let s = jobs[0].sampling.clone();
            let (group, rest): (Vec<Job>, Vec<Job>) =
                jobs.into_iter().partition(|j| j.sampling == s);
            jobs = rest;
            let prompts: Vec<String> = group.iter().flat_map(|j| j.prompts.clone()).collect();
            stats.batches.fetch_add(1, Ordering::SeqCst);
            stats
                .largest_batch
                .fetch_max(prompts.len(), Ordering::SeqCst);
            let out = gen.generate(&prompts, &s);
            let out = match out {
                Ok(v) if v.len() == prompts.len() => Ok(v),
                Ok(v) => Err(format!(
                    "the generator returned {} completions for {} prompts",
                    v.len(),
                    prompts.len()
                )),
                Err(e) => Err(e.to_string()),
            };
            let mut it = out.map(Vec::into_iter);
            for j in group {
                let k = j.prompts.len();
                let r = match &mut it {
                    Ok(gens) => Ok(gens.by_ref().take(k).collect()),
                    Err(e) => Err(e.clone()),
                };
                stats.in_flight.fetch_sub(1, Ordering::SeqCst);
                let _ = j.reply.send(r);
            }
        }
    }
}

/// An HTTP error answer in the OpenAI schema.
struct Reject {
    status: u16,
    kind: &'static str,
    param: Option<&'static str>,
    message: String,
}

fn bad(param: Option<&'static str>, message: impl Into<String>) -> Reject {
    Reject {
        status: 400,
        kind: "invalid_request_error",
        param,
        message: message.into(),
    }
}

fn route(method: &str, path: &str, body: &[u8], ctx: &Ctx) -> (u16, Value) {
    let result: std::result::Result<Value, Reject> = match (method, path) {
        ("GET", "/health") => Ok(json!({
            "status": if ctx.stop.load(Ordering::SeqCst) { "shutting_down" } else { "ok" },
            "model": ctx.cfg.model_name,
            "queued": ctx.stats.queued.load(Ordering::SeqCst),
            "in_flight": ctx.stats.in_flight.load(Ordering::SeqCst),
            "connections": ctx.connections.load(Ordering::SeqCst),
            "batches": ctx.stats.batches.load(Ordering::SeqCst),
            "largest_batch": ctx.stats.largest_batch.load(Ordering::SeqCst),
            "completed": ctx.stats.completed.load(Ordering::SeqCst),
            "rejected": ctx.stats.rejected.load(Ordering::SeqCst),
        })),
        ("GET", "/v1/models") => Ok(json!({
            "object": "list",
            "data": [{"id": ctx.cfg.model_name, "object": "model", "owned_by": "corplex"}],
        })),
        ("POST", "/v1/completions") => complete(body, ctx, false),
        ("POST", "/v1/chat/completions") => complete(body, ctx, true),
        (_, "/health" | "/v1/models" | "/v1/completions" | "/v1/chat/completions") => Err(Reject {
            status: 405,
            kind: "invalid_request_error",
            param: None,
            message: format!("{method} is not allowed on {path}"),
        }),
        _ => Err(Reject {
            status: 404,
            kind: "invalid_request_error",
            param: None,
            message: format!("no route {path}"),
        }),
    };
    match result {
        Ok(v) => {
            if path.ends_with("completions") {
                ctx.stats.completed.fetch_add(1, Ordering::SeqCst);
            }
            (200, v)
        }
        Err(r) => {
            ctx.stats.rejected.fetch_add(1, Ordering::SeqCst);
            (r.status, error_body(r.kind, r.param, &r.message))
        }
    }
}

/// The planner prompt for a text: a prompt that starts with `<|sos|>` is
/// used as it is; one with `Objects=` and `Command=` lines is rewritten into
/// the canonical prompt; anything else is used as it is (completions) or as
/// the command with an empty objects list (chat).
pub fn planner_prompt(text: &str, objects: Option<&[String]>, chat: bool) -> String {
    if let Some(o) = objects {
        return prompt_text(o, text);
    }
    if text.starts_with(SOS) {
        return text.to_string();
    }
    if let Some((o, c)) = crate::world::parse_prompt(text) {
        return prompt_text(&o, &c);
    }
    if chat {
        prompt_text(&[], text)
    } else {
        text.to_string()
    }
}

fn complete(body: &[u8], ctx: &Ctx, chat: bool) -> std::result::Result<Value, Reject> {
    let v: Value = serde_json::from_slice(body)
        .map_err(|e| bad(None, format!("the body is not JSON: {e}")))?;
    let o = v
        .as_object()
        .ok_or_else(|| bad(None, "the body is not a JSON object"))?;
    if o.get("stream").and_then(Value::as_bool) == Some(true) {
        return Err(bad(Some("stream"), "streaming is not supported"));
    }
    if o.get("n").is_some_and(|n| n.as_u64() != Some(1)) {
        return Err(bad(Some("n"), "only n = 1 is supported"));
    }
    let objects: Option<Vec<String>> = match o.get("objects") {
        None | Some(Value::Null) => None,
        Some(Value::Array(a)) => Some(
            a.iter()
                .map(|x| x.as_str().map(str::to_string))
                .collect::<Option<Vec<_>>>()
                .ok_or_else(|| bad(Some("objects"), "objects must be a list of strings"))?,
        ),
        Some(_) => return Err(bad(Some("objects"), "objects must be a list of strings")),
    };
    let prompts: Vec<String> = if chat {
        let msgs = o
            .get("messages")
            .and_then(Value::as_array)
            .ok_or_else(|| bad(Some("messages"), "messages must be a list"))?;
        let user = msgs
            .iter()
            .rev()
            .find(|m| m.get("role").and_then(Value::as_str) == Some("user"))
            .ok_or_else(|| bad(Some("messages"), "no user message"))?;
        let content = user.get("content").and_then(Value::as_str).ok_or_else(|| {
            bad(
                Some("messages"),
                "a user message's content must be a string",
            )
        })?;
        vec![planner_prompt(content, objects.as_deref(), true)]
    } else {
        let texts: Vec<String> = match o.get("prompt") {
            Some(Value::String(s)) => vec![s.clone()],
            Some(Value::Array(a)) if !a.is_empty() => a
                .iter()
                .map(|x| x.as_str().map(str::to_string))
                .collect::<Option<Vec<_>>>()
                .ok_or_else(|| {
                    bad(
                        Some("prompt"),
                        "prompt must be a string or a list of strings",
                    )
                })?,
            _ => {
                return Err(bad(
                    Some("prompt"),
                    "prompt must be a string or a list of strings",
                ))
            }
        };
        if texts.len() > ctx.cfg.max_batch.max(1) {
            return Err(bad(
                Some("prompt"),
                format!("at most {} prompts per request", ctx.cfg.max_batch.max(1)),
            ));
        }
        texts
            .iter()
            .map(|t| planner_prompt(t, objects.as_deref(), false))
            .collect()
    };
    let max_tokens = match o
        .get("max_tokens")
        .or_else(|| o.get("max_completion_tokens"))
    {
        None | Some(Value::Null) => ctx.cfg.default_max_tokens.min(ctx.cfg.max_tokens_limit),
        Some(x) => match x.as_u64() {
            Some(n) if n >= 1 && n as usize <= ctx.cfg.max_tokens_limit => n as usize,
            Some(n) if n >= 1 => {
                return Err(bad(
                    Some("max_tokens"),
                    format!(
                        "max_tokens is {n}; this server allows at most {}",
                        ctx.cfg.max_tokens_limit
                    ),
                ))
            }
            _ => {
                return Err(bad(
                    Some("max_tokens"),
                    "max_tokens must be a positive integer",
                ))
            }
        },
    };
    let num = |k: &'static str| -> std::result::Result<Option<f64>, Reject> {
        match o.get(k) {
            None | Some(Value::Null) => Ok(None),
            Some(x) => x
                .as_f64()
                .map(Some)
                .ok_or_else(|| bad(Some(k), format!("{k} must be a number"))),
        }
    };
    let temperature = num("temperature")?.unwrap_or(0.0);
    if !(0.0..=2.0).contains(&temperature) {
        return Err(bad(
            Some("temperature"),
            "temperature must be between 0 and 2",
        ));
    }
    let top_p = num("top_p")?;
    if top_p.is_some_and(|p| !(p > 0.0 && p <= 1.0)) {
        return Err(bad(Some("top_p"), "top_p must be in (0, 1]"));
    }
    let top_k = num("top_k")?.map(|k| k.max(1.0) as usize);
    let seed = match o.get("seed") {
        None | Some(Value::Null) => 0,
        Some(x) => x
            .as_u64()
            .ok_or_else(|| bad(Some("seed"), "seed must be a non-negative integer"))?,
    };
    let grounded = match o.get("grounded") {
        None | Some(Value::Null) => ctx.cfg.grounded,
        Some(Value::Bool(g)) => *g,
        Some(_) => return Err(bad(Some("grounded"), "grounded must be true or false")),
    };
    let stops: Vec<String> = match o.get("stop") {
        None | Some(Value::Null) => vec![],
        Some(Value::String(s)) => vec![s.clone()],
        Some(Value::Array(a)) => a
            .iter()
            .filter_map(Value::as_str)
            .map(str::to_string)
            .collect(),
        Some(_) => {
            return Err(bad(
                Some("stop"),
                "stop must be a string or a list of strings",
            ))
        }
    };
    let context = ctx.gen.context_len();
    let mut prompt_tokens = Vec::with_capacity(prompts.len());
    for p in &prompts {
        let n = ctx.gen.count_tokens(p).map_err(|e| Reject {
            status: 500,
            kind: "server_error",
            param: None,
            message: e.to_string(),
        })?;
        if n + max_tokens > context {
            return Err(bad(
                Some("max_tokens"),
                format!(
                    "the prompt has {n} tokens; with max_tokens {max_tokens} that is past the model's context of {context}"
                ),
            ));
        }
        prompt_tokens.push(n);
    }
    let sampling = Sampling {
        max_new_tokens: max_tokens,
        temperature: temperature as f32,
        top_k,
        top_p: top_p.map(|p| p as f32),
        seed,
        grounded,
    };
    let (tx, rx) = mpsc::channel();
    let job = Job {
        prompts,
        sampling,
        reply: tx,
    };
    ctx.stats.queued.fetch_add(1, Ordering::SeqCst);
    if let Err(e) = ctx.queue.try_send(job) {
        ctx.stats.queued.fetch_sub(1, Ordering::SeqCst);
        return Err(Reject {
            status: 503,
            kind: "overloaded",
            param: None,
            message: match e {
                TrySendError::Full(_) => format!(
                    "the queue is full ({} requests waiting); retry later",
                    ctx.cfg.max_queue
                ),
                TrySendError::Disconnected(_) => "the server is shutting down".into(),
            },
        });
    }
    let gens = rx
        .recv()
        .map_err(|_| Reject {
            status: 503,
            kind: "server_error",
            param: None,
            message: "the generator stopped".into(),
        })?
        .map_err(|e| Reject {
            status: 500,
            kind: "server_error",
            param: None,
            message: e,
        })?;
    let created = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let id = ctx.next_id.fetch_add(1, Ordering::SeqCst);
    let (mut ptok, mut ctok) = (0, 0);
    let mut choices = Vec::new();
    for (i, g) in gens.into_iter().enumerate() {
        let mut text = g.text;
        let mut finish = g.finish_reason;
        if let Some(cut) = stops.iter().filter_map(|s| text.find(s.as_str())).min() {
            text.truncate(cut);
            finish = FinishReason::Stop;
        }
        let fr = match finish {
            FinishReason::Stop => "stop",
            FinishReason::Length => "length",
        };
        ptok += prompt_tokens.get(i).copied().unwrap_or(g.prompt_tokens);
        ctok += g.completion_tokens;
        choices.push(if chat {
            json!({"index": i, "message": {"role": "assistant", "content": text}, "finish_reason": fr})
        } else {
            json!({"index": i, "text": text, "logprobs": null, "finish_reason": fr})
        });
    }
    Ok(json!({
        "id": if chat { format!("chatcmpl-{id}") } else { format!("cmpl-{id}") },
        "object": if chat { "chat.completion" } else { "text_completion" },
        "created": created,
        "model": ctx.cfg.model_name,
        "choices": choices,
        "usage": {"prompt_tokens": ptok, "completion_tokens": ctok, "total_tokens": ptok + ctok},
    }))
}

/// A small blocking HTTP/1.1 client with keep-alive (for the load generator
/// and the tests).
pub struct Client {
    addr: SocketAddr,
    conn: Option<BufReader<TcpStream>>,
    timeout: Duration,
}

impl Client {
    /// A client for a server address.
    pub fn new(addr: SocketAddr) -> Client {
        Client {
            addr,
            conn: None,
            timeout: Duration::from_secs(120),
        }
    }

    /// Send a request and read the answer: status and body. A failed
    /// exchange drops the connection (the next request reconnects).
    pub fn request(
        &mut self,
        method: &str,
        path: &str,
        body: &[u8],
    ) -> std::io::Result<(u16, Vec<u8>)> {
        let r = self.exchange(method, path, body);
        if r.is_err() {
            self.conn = None;
        }
        r
    }

    fn exchange(
        &mut self,
        method: &str,
        path: &str,
        body: &[u8],
    ) -> std::io::Result<(u16, Vec<u8>)> {
        use std::io::{Error as IoError, ErrorKind};
        if self.conn.is_none() {
            let s = TcpStream::connect_timeout(&self.addr, self.timeout)?;
            s.set_read_timeout(Some(self.timeout))?;
            s.set_nodelay(true)?;
            self.conn = Some(BufReader::new(s));
        }
        let conn = self.conn.as_mut().expect("connected");
        let head = format!(
            "{method} {path} HTTP/1.1\r\nHost: {}\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n",
            self.addr,
            body.len()
        );
        let s = conn.get_mut();
        s.write_all(head.as_bytes())?;
        s.write_all(body)?;
        s.flush()?;
        let mut line = String::new();
        if conn.read_line(&mut line)? == 0 {
            return Err(IoError::new(ErrorKind::UnexpectedEof, "connection closed"));
        }
        let status: u16 = line
            .split_whitespace()
            .nth(1)
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| {
                IoError::new(ErrorKind::InvalidData, format!("bad status line {line:?}"))
            })?;
        let (mut len, mut chunked, mut close) = (None, false, false);
        loop {
            line.clear();
            if conn.read_line(&mut line)? == 0 {
                return Err(IoError::new(
                    ErrorKind::UnexpectedEof,
                    "connection closed in headers",
                ));
            }
            let l = line.trim_end();
            if l.is_empty() {
                break;
            }
            if let Some((k, v)) = l.split_once(':') {
                let (k, v) = (k.trim().to_ascii_lowercase(), v.trim());
                match k.as_str() {
                    "content-length" => len = v.parse::<usize>().ok(),
                    "transfer-encoding" => chunked = v.eq_ignore_ascii_case("chunked"),
                    "connection" => close = v.eq_ignore_ascii_case("close"),
                    _ => {}
                }
            }
        }
        let mut out = Vec::new();
        if chunked {
            loop {
                line.clear();
                conn.read_line(&mut line)?;
                let n = usize::from_str_radix(line.trim().split(';').next().unwrap_or(""), 16)
                    .map_err(|_| IoError::new(ErrorKind::InvalidData, "bad chunk size"))?;
                let mut chunk = vec![0; n + 2];
                conn.read_exact(&mut chunk)?;
                if n == 0 {
                    break;
                }
                out.extend_from_slice(&chunk[..n]);
            }
        } else if let Some(n) = len {
            out.resize(n, 0);
            conn.read_exact(&mut out)?;
        } else {
            conn.read_to_end(&mut out)?;
            close = true;
        }
        if close {
            self.conn = None;
        }
        Ok((status, out))
    }
}

/// `host:port` of an `http://host:port[/...]` URL, resolved.
pub fn resolve_url(url: &str) -> Result<SocketAddr> {
    let rest = url.strip_prefix("http://").unwrap_or(url);
    let hostport = rest.split('/').next().unwrap_or(rest);
    hostport
        .to_socket_addrs()
        .map_err(|e| Error::Usage(format!("cannot resolve {url:?}: {e}")))?
        .next()
        .ok_or_else(|| Error::Usage(format!("{url:?} resolves to no address")))
}

/// What a load run measured.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LoadReport {
    /// Requests sent.
    pub requests: usize,
    /// Concurrent clients.
    pub concurrency: usize,
    /// Requests that failed (I/O error or a status other than 200).
    pub errors: usize,
    /// Wall time of the run, in seconds.
    pub seconds: f64,
    /// Requests per second.
    pub requests_per_second: f64,
    /// Median latency, ms.
    pub p50_ms: f64,
    /// 90th percentile latency, ms.
    pub p90_ms: f64,
    /// 99th percentile latency, ms.
    pub p99_ms: f64,
    /// Slowest request, ms.
    pub max_ms: f64,
    /// Completion tokens reported by the server, in all.
    pub completion_tokens: u64,
}

/// Nearest-rank percentile of sorted values.
fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let k = ((p / 100.0) * sorted.len() as f64).ceil() as usize;
    sorted[k.clamp(1, sorted.len()) - 1]
}

/// Send `requests` POSTs of the bodies (cycled) from `concurrency` threads,
/// each on its own keep-alive connection.
pub fn load(
    addr: SocketAddr,
    path: &str,
    bodies: &[Vec<u8>],
    concurrency: usize,
    requests: usize,
) -> LoadReport {
    let next = AtomicUsize::new(0);
    let lat = Mutex::new(Vec::with_capacity(requests));
    let errors = AtomicUsize::new(0);
    let tokens = AtomicU64::new(0);
    let t0 = Instant::now();
    std::thread::scope(|s| {
        for _ in 0..concurrency.max(1) {
            s.spawn(|| {
                let mut c = Client::new(addr);
                let mut mine = Vec::new();
                loop {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    if i >= requests {
                        break;
                    }
                    let body = &bodies[i % bodies.len()];
                    let t = Instant::now();
                    match c.request("POST", path, body) {
                        Ok((200, b)) => {
                            mine.push(t.elapsed().as_secs_f64() * 1000.0);
                            let n = serde_json::from_slice::<Value>(&b)
                                .ok()
                                .and_then(|v| v["usage"]["completion_tokens"].as_u64())
                                .unwrap_or(0);
                            tokens.fetch_add(n, Ordering::Relaxed);
                        }
                        _ => {
                            errors.fetch_add(1, Ordering::SeqCst);
                        }
                    }
                }
                lat.lock().expect("latencies").extend(mine);
            });
        }
    });
    let seconds = t0.elapsed().as_secs_f64();
    let mut l = lat.into_inner().expect("latencies");
    l.sort_by(f64::total_cmp);
    LoadReport {
        requests,
        concurrency: concurrency.max(1),
        errors: errors.load(Ordering::SeqCst),
        seconds,
        requests_per_second: requests as f64 / seconds.max(1e-9),
        p50_ms: percentile(&l, 50.0),
        p90_ms: percentile(&l, 90.0),
        p99_ms: percentile(&l, 99.0),
        max_ms: l.last().copied().unwrap_or(0.0),
        completion_tokens: tokens.load(Ordering::SeqCst),
    }
}

/// `corplex serve`
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// The trained planner's folder.
    #[arg(
        long,
        value_name = "DIR",
        required_unless_present = "oracle",
        conflicts_with = "oracle"
    )]
    pub model: Option<PathBuf>,
    /// Serve the world's reference planner instead of a model (wiring and load tests).
    #[arg(long)]
    pub oracle: bool,
    /// Address to listen on (loopback unless --allow-remote).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub addr: String,
    /// Allow a non-loopback address.
    #[arg(long)]
    pub allow_remote: bool,
    /// Most open connections (one thread each; more get 503).
    #[arg(long, default_value_t = 64)]
    pub max_connections: usize,
    /// Most prompts per generator call.
    #[arg(long, default_value_t = 16)]
    pub max_batch: usize,
    /// How long to wait for more requests to fill a batch, in ms.
    #[arg(long, default_value_t = 2)]
    pub batch_wait_ms: u64,
    /// Requests queued before new ones get 503.
    #[arg(long, default_value_t = 256)]
    pub max_queue: usize,
    /// Largest request body in bytes (larger: 413).
    #[arg(long, default_value_t = 65536)]
    pub max_body_bytes: usize,
    /// Largest max_tokens a request may ask for (larger: 400).
    #[arg(long, default_value_t = 1024)]
    pub max_tokens: usize,
    /// max_tokens when a request gives none.
    #[arg(long, default_value_t = 256)]
    pub default_max_tokens: usize,
    /// Grounded decoding by default: plans name only objects of the prompt's
    /// `Objects=` list (a request's `"grounded": false` turns it off).
    #[arg(long)]
    pub grounded: bool,
}

/// Run `corplex serve` until SIGINT/SIGTERM.
pub fn run(a: &ServeArgs) -> Result<()> {
    let addr = resolve_url(&a.addr)?;
    if !addr.ip().is_loopback() && !a.allow_remote {
        return Err(Error::Usage(format!(
            "{} is not a loopback address; pass --allow-remote to listen on it",
            a.addr
        )));
    }
    let (gen, name): (Arc<dyn Generator>, String) = match &a.model {
        Some(dir) => (
            Arc::from(crate::world::load_planner(dir)?),
            dir.file_name().map_or("corplex-planner".into(), |n| {
                n.to_string_lossy().into_owned()
            }),
        ),
        None => (
            Arc::new(crate::world::OracleGenerator),
            "world-oracle".into(),
        ),
    };
    let cfg = ServeConfig {
        addr: addr.to_string(),
        model_name: name.clone(),
        max_connections: a.max_connections,
        max_batch: a.max_batch,
        batch_wait: Duration::from_millis(a.batch_wait_ms),
        max_queue: a.max_queue,
        max_body_bytes: a.max_body_bytes,
        max_tokens_limit: a.max_tokens,
        default_max_tokens: a.default_max_tokens,
        grounded: a.grounded,
    };
    let server = Server::start(gen, cfg)?;
    eprintln!("corplex: serving {name} on http://{}", server.addr());
    server.run_until_signal()
}

/// `corplex serve-bench`
#[derive(Debug, Args)]
pub struct ServeBenchArgs {
    /// The server.
    #[arg(long, default_value = "http://127.0.0.1:8080")]
    pub url: String,
    /// Concurrent clients (one keep-alive connection each).
    #[arg(long, default_value_t = 8)]
    pub concurrency: usize,
    /// Requests in all.
    #[arg(long, default_value_t = 1000)]
    pub requests: usize,
    /// Take the prompts from this COST dataset (cycled); default: one tabletop prompt.
    #[arg(long, value_name = "FILE")]
    pub dataset: Option<PathBuf>,
    /// max_tokens of every request.
    #[arg(long, default_value_t = 256)]
    pub max_tokens: usize,
    /// Use /v1/chat/completions instead of /v1/completions.
    #[arg(long)]
    pub chat: bool,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Run `corplex serve-bench`.
pub fn run_bench(a: &ServeBenchArgs) -> Result<()> {
    let addr = resolve_url(&a.url)?;
    let pairs: Vec<(Vec<String>, String)> = match &a.dataset {
        Some(p) => crate::cost::Dataset::read(p)?
            .records
            .into_iter()
            .map(|r| (r.objects_on_table, r.command))
            .collect(),
        None => vec![(
            vec![
                "Yellow square block".into(),
                "Red square block".into(),
                "Yellow bowl".into(),
                "Green square block".into(),
            ],
            "Arrange the square blocks in different corners.".into(),
        )],
    };
    if pairs.is_empty() {
        return Err(Error::Usage("the dataset has no records".into()));
    }
    let bodies: Vec<Vec<u8>> = pairs
        .iter()
        .map(|(o, c)| {
            let v = if a.chat {
                json!({"messages": [{"role": "user", "content": c}], "objects": o, "max_tokens": a.max_tokens})
            } else {
                json!({"prompt": prompt_text(o, c), "max_tokens": a.max_tokens})
            };
            v.to_string().into_bytes()
        })
        .collect();
    let path = if a.chat {
        "/v1/chat/completions"
    } else {
        "/v1/completions"
    };
    let r = load(addr, path, &bodies, a.concurrency, a.requests);
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r).expect("json"));
    } else {
        println!(
            "{} requests, {} concurrent, {} errors in {:.2}s: {:.1} req/s, p50 {:.2} ms, p90 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
            r.requests,
            r.concurrency,
            r.errors,
            r.seconds,
            r.requests_per_second,
            r.p50_ms,
            r.p90_ms,
            r.p99_ms,
            r.max_ms
        );
    }
    if r.errors > 0 {
        return Err(Error::Other(format!(
            "{} of {} requests failed",
            r.errors, r.requests
        )));
    }
    Ok(())
}
