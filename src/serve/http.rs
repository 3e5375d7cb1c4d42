//! The HTTP layer, on `tiny_http`: [`Server`] binds, one dispatcher thread
//! takes the requests `tiny_http` has read (it keeps a thread per
//! keep-alive connection) and answers each on a thread of its own, routing
//! it to `/health`, `/v1/models` or the completions endpoints. At most
//! [`ServeConfig::max_requests`] completion requests are handled at once
//! (body read, queued or generating); more get 503.

use std::io::Read;
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{self, SyncSender};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use serde_json::{json, Value};

use super::batcher::{self, Job, Stats};
use super::openai::{self, error_body, Reject};
use crate::error::{Error, Result};
use crate::lm::Generator;

/// Limits and batching of the server.
#[derive(Debug, Clone)]
pub struct ServeConfig {
    /// Address to bind (`127.0.0.1:8080`; port 0 picks a free one).
    pub addr: String,
    /// The model name reported in responses.
    pub model_name: String,
    /// Most completion requests handled at once (body read, queued or
    /// generating; more get 503). `tiny_http` gives no hold on its
    /// connections, so this bounds requests, not connections.
    pub max_requests: usize,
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
            max_requests: 64,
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

struct Ctx {
    cfg: ServeConfig,
    gen: Arc<dyn Generator>,
    stats: Arc<Stats>,
    queue: SyncSender<Job>,
    next_id: AtomicU64,
    stop: Arc<AtomicBool>,
    /// Completion requests being handled.
    open: AtomicUsize,
}

/// A running server.
pub struct Server {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    dispatcher: Option<JoinHandle<()>>,
    batcher: Option<JoinHandle<()>>,
    stats: Arc<Stats>,
}

/// How often the dispatcher looks at the stop flag.
const TICK: Duration = Duration::from_millis(50);

/// A request claiming a body longer than this (and than the body limit)
/// is dropped unanswered: `tiny_http` reads an unread body away when a
/// request is dropped, into one buffer of the claimed length, so answering
/// it (413) would let a client make the server allocate what it claims.
const DRAIN_CAP: usize = 16 << 20;

/// Let the sockets `tiny_http` accepts inherit `TCP_NODELAY` (Linux copies
/// it from the listening socket): it writes a response's head and a body
/// over its 1 KiB buffer in two writes, which Nagle's algorithm would hold
/// back for the client's delayed ACK.
#[cfg(unix)]
pub fn set_nodelay(listener: &TcpListener) {
    use std::os::fd::AsRawFd;
    let one: libc::c_int = 1;
    // SAFETY: the descriptor is the listener's, open for the whole call; the
    // option value points to a live c_int whose size is the one passed.
    let _ = unsafe {
        libc::setsockopt(
            listener.as_raw_fd(),
            libc::IPPROTO_TCP,
            libc::TCP_NODELAY,
            (&one as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
}

/// Let accepted sockets inherit `TCP_NODELAY` (not on this platform).
#[cfg(not(unix))]
pub fn set_nodelay(_: &TcpListener) {}

impl Server {
    /// Bind and start the dispatcher and the batcher.
    pub fn start(gen: Arc<dyn Generator>, cfg: ServeConfig) -> Result<Server> {
        let listener = TcpListener::bind(&cfg.addr)
            .map_err(|e| Error::Usage(format!("cannot listen on {}: {e}", cfg.addr)))?;
        let addr = listener
            .local_addr()
            .map_err(|e| Error::Other(format!("no local address: {e}")))?;
        set_nodelay(&listener);
        let http = tiny_http::Server::from_listener(listener, None)
            .map_err(|e| Error::Other(format!("cannot serve on {addr}: {e}")))?;
        let stats = Arc::new(Stats::default());
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = mpsc::sync_channel::<Job>(cfg.max_queue.max(1));
        let batcher = {
            let gen = Arc::clone(&gen);
            let stats = Arc::clone(&stats);
            let (max_batch, wait) = (cfg.max_batch.max(1), cfg.batch_wait);
            std::thread::Builder::new()
                .name("serve-batcher".into())
                .spawn(move || batcher::batch_loop(rx, gen.as_ref(), &stats, max_batch, wait))
                .map_err(|e| Error::Other(format!("cannot start the batcher: {e}")))?
        };
        let ctx = Arc::new(Ctx {
            cfg,
            gen,
            stats: Arc::clone(&stats),
            queue: tx,
            next_id: AtomicU64::new(1),
            stop: Arc::clone(&stop),
            open: AtomicUsize::new(0),
        });
        let dispatcher = std::thread::Builder::new()
            .name("serve-dispatch".into())
            .spawn(move || dispatch_loop(http, addr, ctx))
            .map_err(|e| Error::Other(format!("cannot start the dispatcher: {e}")))?;
        Ok(Server {
            addr,
            stop,
            dispatcher: Some(dispatcher),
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

    /// Stop taking requests, answer the ones already taken (requests read
    /// but not yet taken get 503), close the listening socket and return
    /// when every request thread and the batcher have ended. Idle
    /// keep-alive connections stay open until their client closes them
    /// (`tiny_http` does not hand them out).
    pub fn shutdown(mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(d) = self.dispatcher.take() {
            let _ = d.join();
        }
        // The request threads held the queue's senders: the batcher ends
        // once it has answered every queued job.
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

/// Take requests until the stop flag, each answered on its own thread; then
/// refuse the ones already read, close the listener and wait for the
/// request threads.
fn dispatch_loop(http: tiny_http::Server, addr: SocketAddr, ctx: Arc<Ctx>) {
    let mut threads: Vec<JoinHandle<()>> = Vec::new();
    let spawn = |rq: tiny_http::Request, refuse: bool, threads: &mut Vec<JoinHandle<()>>| {
        threads.retain(|h| !h.is_finished());
        let c = Arc::clone(&ctx);
        match std::thread::Builder::new()
            .name("serve-request".into())
            .spawn(move || handle(rq, &c, refuse))
        {
            Ok(h) => threads.push(h),
            // The request went with the closure: tiny_http answers 500.
            Err(e) => eprintln!("corplex: serve: cannot start a request thread: {e}"),
        }
    };
    let mut kicked = std::time::Instant::now();
    while !ctx.stop.load(Ordering::SeqCst) {
        if kicked.elapsed() >= TICK {
            kick(addr, TICK);
            kicked = std::time::Instant::now();
        }
        match http.recv_timeout(TICK) {
            Ok(Some(rq)) => spawn(rq, false, &mut threads),
            Ok(None) => {}
            // tiny_http stops accepting after an accept error; the
            // connections it has go on.
            Err(e) => eprintln!("corplex: serve: {e}"),
        }
    }
    while let Ok(Some(rq)) = http.try_recv() {
        spawn(rq, true, &mut threads);
    }
    drop(http);
    // tiny_http's acceptor closes the socket after one more accept.
    for _ in 0..500 {
        match TcpStream::connect_timeout(&addr, Duration::from_millis(100)) {
            Ok(_) => std::thread::sleep(Duration::from_millis(2)),
            Err(_) => break,
        }
    }
    for t in threads {
        let _ = t.join();
    }
}

/// Open and close a connection to the server. `tiny_http`'s thread pool
/// can leave a just-accepted connection queued while all its threads serve
/// long-lived connections (two connections accepted within one idle
/// thread's wake-up both count on that thread); a new connection makes the
/// pool start a thread or wake one, which then takes the queued connection
/// first. The dispatcher does this every `TICK` (the generate tests'
/// mock server every 20 ms), waiting at most `timeout` for the connection.
pub fn kick(addr: SocketAddr, timeout: Duration) {
    let _ = TcpStream::connect_timeout(&addr, timeout);
}

/// A slot among [`ServeConfig::max_requests`], given back on drop.
struct Slot<'a>(&'a AtomicUsize);

impl<'a> Slot<'a> {
    fn take(ctx: &'a Ctx) -> std::result::Result<Slot<'a>, Reject> {
        let n = ctx.open.fetch_add(1, Ordering::SeqCst);
        let slot = Slot(&ctx.open);
        if n >= ctx.cfg.max_requests.max(1) {
            return Err(Reject {
                status: 503,
                kind: "overloaded",
                param: None,
                message: format!(
                    "{n} requests are in progress (at most {}); retry later",
                    ctx.cfg.max_requests.max(1)
                ),
            });
        }
        Ok(slot)
    }
}

impl Drop for Slot<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

/// Answer one request (with 503 when `refuse`: the server is stopping).
fn handle(mut rq: tiny_http::Request, ctx: &Ctx, refuse: bool) {
    if rq
        .body_length()
        .is_some_and(|n| n > DRAIN_CAP.max(ctx.cfg.max_body_bytes))
    {
        ctx.stats.rejected.fetch_add(1, Ordering::SeqCst);
        // Neither answered nor dropped (see DRAIN_CAP): its connection
        // thread waits for good.
        std::mem::forget(rq);
        return;
    }
    let method = rq.method().as_str().to_string();
    let path = rq.url().split('?').next().unwrap_or("").to_string();
    let (status, v) = if refuse {
        ctx.stats.rejected.fetch_add(1, Ordering::SeqCst);
        let body = error_body("overloaded", None, "the server is shutting down");
        (503, body)
    } else {
        route(&mut rq, &method, &path, ctx)
    };
    let mut resp = tiny_http::Response::from_string(v.to_string()).with_status_code(status);
    if let Ok(h) = tiny_http::Header::from_bytes(&b"Content-Type"[..], &b"application/json"[..]) {
        resp.add_header(h);
    }
    let _ = rq.respond(resp);
}

/// The body, at most `limit` bytes (more: 413).
fn read_body(rq: &mut tiny_http::Request, limit: usize) -> std::result::Result<Vec<u8>, Reject> {
    let too_large = || Reject {
        status: 413,
        kind: "invalid_request_error",
        param: None,
        message: format!("request body larger than {limit} bytes"),
    };
    if rq.body_length().is_some_and(|n| n > limit) {
        return Err(too_large());
    }
    let mut body = Vec::new();
    rq.as_reader()
        .take(limit as u64 + 1)
        .read_to_end(&mut body)
        .map_err(|e| openai::bad(None, format!("cannot read the body: {e}")))?;
    if body.len() > limit {
        return Err(too_large());
    }
    Ok(body)
}

fn route(rq: &mut tiny_http::Request, method: &str, path: &str, ctx: &Ctx) -> (u16, Value) {
    let result: std::result::Result<Value, Reject> = match (method, path) {
        ("GET", "/health") => Ok(json!({
            "status": if ctx.stop.load(Ordering::SeqCst) { "shutting_down" } else { "ok" },
            "model": ctx.cfg.model_name,
            "queued": ctx.stats.queued.load(Ordering::SeqCst),
            "in_flight": ctx.stats.in_flight.load(Ordering::SeqCst),
            "open_requests": ctx.open.load(Ordering::SeqCst),
            "batches": ctx.stats.batches.load(Ordering::SeqCst),
            "largest_batch": ctx.stats.largest_batch.load(Ordering::SeqCst),
            "completed": ctx.stats.completed.load(Ordering::SeqCst),
            "rejected": ctx.stats.rejected.load(Ordering::SeqCst),
        })),
        ("GET", "/v1/models") => Ok(json!({
            "object": "list",
            "data": [{"id": ctx.cfg.model_name, "object": "model", "owned_by": "corplex"}],
        })),
        ("POST", "/v1/completions") => complete(rq, ctx, false),
        ("POST", "/v1/chat/completions") => complete(rq, ctx, true),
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
            (r.status, r.body())
        }
    }
}

/// A completions request: a slot, the body, the checks, the batcher.
fn complete(
    rq: &mut tiny_http::Request,
    ctx: &Ctx,
    chat: bool,
) -> std::result::Result<Value, Reject> {
    let _slot = Slot::take(ctx)?;
    let body = read_body(rq, ctx.cfg.max_body_bytes)?;
    let mut p = openai::parse(&body, &ctx.cfg, ctx.gen.as_ref(), chat)?;
    let prompts = std::mem::take(&mut p.prompts);
    let gens = batcher::submit(
        &ctx.queue,
        &ctx.stats,
        ctx.cfg.max_queue,
        prompts,
        p.sampling.clone(),
    )?;
    let id = ctx.next_id.fetch_add(1, Ordering::SeqCst);
    Ok(openai::completion_json(&p, gens, id, &ctx.cfg.model_name))
}
