//! A local chat-completions server for tests and the throughput bench, on
//! `tiny_http`: HTTP/1.1 with keep-alive, each request answered on a thread
//! of its own by a handler that sees the request body. Besides normal
//! answers it can send any status (with `Retry-After`), stall without
//! answering, or cut a body short. (`tiny_http` keeps the connection open
//! after a stall or a cut body: the client's timeout ends the exchange.)

use std::io::Write;
use std::net::{SocketAddr, TcpListener};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::Value;

/// What the server does with one request.
#[derive(Debug, Clone)]
pub enum Reply {
    /// A chat completion with this content and `finish_reason`.
    Chat {
        /// The assistant's text.
        content: String,
        /// `stop` or `length`.
        finish: String,
    },
    /// Any status with a body and an optional `Retry-After`.
    Status {
        /// HTTP status.
        code: u16,
        /// `Retry-After` header value.
        retry_after: Option<String>,
        /// Body.
        body: String,
    },
    /// Wait, then give the request up without answering (the connection
    /// stays open: the client's timeout ends the exchange).
    Stall(Duration),
    /// Send the headers of this completion and half its body, then nothing
    /// more (the client's timeout ends the exchange).
    Truncated(String),
}

impl Reply {
    /// A normal completion (`finish_reason: stop`).
    pub fn chat(content: impl Into<String>) -> Reply {
        Reply::Chat {
            content: content.into(),
            finish: "stop".into(),
        }
    }
}

type Handler = dyn Fn(&Value, usize) -> Reply + Send + Sync;

/// A running server; stops accepting when dropped.
pub struct MockServer {
    addr: SocketAddr,
    received: Arc<AtomicUsize>,
    answered: Arc<AtomicUsize>,
    auth: Arc<Mutex<Option<String>>>,
    stop: Arc<AtomicBool>,
}

impl std::fmt::Debug for MockServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MockServer")
            .field("addr", &self.addr)
            .finish()
    }
}

/// The JSON of a chat completion (token counts: whitespace words).
pub fn completion_json(request: &Value, content: &str, finish: &str, n: usize) -> Value {
    let prompt_words: usize = request["messages"]
        .as_array()
        .map(|m| {
            m.iter()
                .map(|x| {
                    x["content"]
                        .as_str()
                        .unwrap_or("")
                        .split_whitespace()
                        .count()
                })
                .sum()
        })
        .unwrap_or(0);
    serde_json::json!({
        "id": format!("mock-{n}"),
        "object": "chat.completion",
        "created": 0,
        "model": request["model"].clone(),
        "choices": [{
            "index": 0,
            "message": {"role": "assistant", "content": content},
            "finish_reason": finish,
        }],
        "usage": {
            "prompt_tokens": prompt_words,
            "completion_tokens": content.split_whitespace().count(),
            "total_tokens": prompt_words + content.split_whitespace().count(),
        }
    })
}

fn header(k: &str, v: &str) -> Option<tiny_http::Header> {
    tiny_http::Header::from_bytes(k.as_bytes(), v.as_bytes()).ok()
}

fn respond(rq: tiny_http::Request, code: u16, extra: Option<tiny_http::Header>, body: Vec<u8>) {
    let mut resp = tiny_http::Response::from_data(body).with_status_code(code);
    for h in header("content-type", "application/json")
        .into_iter()
        .chain(extra)
    {
        resp.add_header(h);
    }
    let _ = rq.respond(resp);
}

struct Shared {
    handler: Arc<Handler>,
    received: Arc<AtomicUsize>,
    answered: Arc<AtomicUsize>,
    auth: Arc<Mutex<Option<String>>>,
}

fn serve(mut rq: tiny_http::Request, sh: &Shared) {
    if let Some(h) = rq.headers().iter().find(|h| h.field.equiv("authorization")) {
        *sh.auth.lock().unwrap_or_else(|p| p.into_inner()) = Some(h.value.as_str().to_string());
    }
    let mut body = Vec::new();
    if rq.as_reader().read_to_end(&mut body).is_err() {
        return;
    }
    let n = sh.received.fetch_add(1, Ordering::SeqCst);
    let req: Value = serde_json::from_slice(&body).unwrap_or(Value::Null);
    match (sh.handler)(&req, n) {
        Reply::Chat { content, finish } => {
            let b = serde_json::to_vec(&completion_json(&req, &content, &finish, n)).expect("JSON");
            respond(rq, 200, None, b);
        }
        Reply::Status {
            code,
            retry_after,
            body,
        } => {
            let extra = retry_after.and_then(|v| header("retry-after", &v));
            respond(rq, code, extra, body.into_bytes());
        }
        Reply::Stall(d) => {
            // Taking the writer answers nothing (dropping the request would
            // answer 500).
            let w = rq.into_writer();
            std::thread::sleep(d);
            drop(w);
            return;
        }
        Reply::Truncated(content) => {
            let b = serde_json::to_vec(&completion_json(&req, &content, "stop", n)).expect("JSON");
            let mut out = format!(
                "HTTP/1.1 200 OK\r\ncontent-type: application/json\r\ncontent-length: {}\r\n\r\n",
                b.len()
            )
            .into_bytes();
            out.extend_from_slice(&b[..b.len() / 2]);
            let mut w = rq.into_writer();
            let _ = w.write_all(&out).and_then(|()| w.flush());
        }
    }
    sh.answered.fetch_add(1, Ordering::SeqCst);
}

impl MockServer {
    /// Start on `127.0.0.1` (a free port) with a handler called with the
    /// request body and the request's 0-based arrival number.
    pub fn start<F>(handler: F) -> std::io::Result<MockServer>
    where
        F: Fn(&Value, usize) -> Reply + Send + Sync + 'static,
    {
        let listener = TcpListener::bind("127.0.0.1:0")?;
        let addr = listener.local_addr()?;
        crate::serve::set_nodelay(&listener);
        let http =
            tiny_http::Server::from_listener(listener, None).map_err(std::io::Error::other)?;
        let stop = Arc::new(AtomicBool::new(false));
        let received = Arc::new(AtomicUsize::new(0));
        let answered = Arc::new(AtomicUsize::new(0));
        let auth = Arc::new(Mutex::new(None));
        let sh = Arc::new(Shared {
            handler: Arc::new(handler),
            received: received.clone(),
            answered: answered.clone(),
            auth: auth.clone(),
        });
        let st = stop.clone();
        std::thread::spawn(move || {
            let tick = Duration::from_millis(20);
            let mut kicked = std::time::Instant::now();
            while !st.load(Ordering::SeqCst) {
                // tiny_http's thread pool can leave a new connection queued
                // while its threads serve kept-alive ones; a connection
                // opened and closed makes it take the queued one (see
                // `serve`'s dispatcher).
                if kicked.elapsed() >= tick {
                    crate::serve::kick(addr, tick);
                    kicked = std::time::Instant::now();
                }
                match http.recv_timeout(tick) {
                    Ok(Some(rq)) => {
                        let sh = Arc::clone(&sh);
                        std::thread::spawn(move || serve(rq, &sh));
                    }
                    Ok(None) => {}
                    Err(_) => break,
                }
            }
        });
        Ok(MockServer {
            addr,
            received,
            answered,
            auth,
            stop,
        })
    }

    /// The `Authorization` header of the latest request that had one.
    pub fn last_authorization(&self) -> Option<String> {
        self.auth.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// The base URL (`http://127.0.0.1:PORT/v1`).
    pub fn url(&self) -> String {
        format!("http://{}/v1", self.addr)
    }

    /// Requests received so far.
    pub fn received(&self) -> usize {
        self.received.load(Ordering::SeqCst)
    }

    /// Responses written so far (stalls excluded).
    pub fn answered(&self) -> usize {
        self.answered.load(Ordering::SeqCst)
    }
}

impl Drop for MockServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
    }
}
