//! The load generator of `corplex serve-bench`: concurrent clients, each a
//! [`Client`] (a `ureq` agent with one keep-alive connection), and the
//! [`LoadReport`] of their latencies.

use std::net::{SocketAddr, ToSocketAddrs};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::error::{Error, Result};

/// A blocking HTTP/1.1 client with keep-alive (for the load generator and
/// the tests): a `ureq` agent that keeps one idle connection to the server.
pub struct Client {
    base: String,
    agent: ureq::Agent,
}

impl Client {
    /// A client for a server address.
    pub fn new(addr: SocketAddr) -> Client {
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .timeout_global(Some(Duration::from_secs(120)))
            .max_idle_connections(1)
            .max_idle_connections_per_host(1)
            .user_agent(concat!("corplex-serve-bench/", env!("CARGO_PKG_VERSION")))
            .build()
            .into();
        Client {
            base: format!("http://{addr}"),
            agent,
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
        let req = ureq::http::Request::builder()
            .method(method)
            .uri(format!("{}{path}", self.base))
            .header("content-type", "application/json");
        let resp = if body.is_empty() {
            let req = req.body(()).map_err(std::io::Error::other)?;
            self.agent.run(req)
        } else {
            let req = req.body(body).map_err(std::io::Error::other)?;
            self.agent.run(req)
        };
        let mut resp = resp.map_err(|e| match e {
            ureq::Error::Io(e) => e,
            e => std::io::Error::other(e),
        })?;
        let status = resp.status().as_u16();
        let out = resp
            .body_mut()
            .with_config()
            .limit(64 << 20)
            .read_to_vec()
            .map_err(std::io::Error::other)?;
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
/// each with its own [`Client`] (one keep-alive connection).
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
                lat.lock().unwrap_or_else(|p| p.into_inner()).extend(mine);
            });
        }
    });
    let seconds = t0.elapsed().as_secs_f64();
    let mut l = lat.into_inner().unwrap_or_else(|p| p.into_inner());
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
