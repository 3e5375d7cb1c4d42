//! A local chat-completions server for tests and the throughput bench:
//! HTTP/1.1 with keep-alive, a thread per connection, answers chosen by a
//! handler from the request body. Besides normal answers it can send any
//! status (with `Retry-After`), stall without answering, or cut a body
//! short and close the connection.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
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
    /// Wait, then close the connection without answering.
    Stall(Duration),
    /// Send the headers of this completion and half its body, then close.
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

fn reason(code: u16) -> &'static str {
    match code {
        200 => "OK",
        400 => "Bad Request",
        401 => "Unauthorized",
        404 => "Not Found",
        429 => "Too Many Requests",
        500 => "Internal Server Error",
        502 => "Bad Gateway",
        503 => "Service Unavailable",
        _ => "Status",
    }
}

fn write_response(
    s: &mut TcpStream,
    code: u16,
    extra: &str,
    body: &[u8],
    send: usize,
) -> std::io::Result<()> {
    let head = format!(
        "HTTP/1.1 {code} {}\r\ncontent-type: application/json\r\ncontent-length: {}\r\n{extra}\r\n",
        reason(code),
        body.len()
    );
    let mut buf = head.into_bytes();
    buf.extend_from_slice(&body[..send.min(body.len())]);
    s.write_all(&buf)?;
    s.flush()
}

struct Shared {
    handler: Arc<Handler>,
    received: Arc<AtomicUsize>,
    answered: Arc<AtomicUsize>,
    auth: Arc<Mutex<Option<String>>>,
}

fn serve(stream: TcpStream, sh: Shared) {
    let Shared {
        handler,
        received,
        answered,
        auth,
    } = sh;
    let _ = stream.set_nodelay(true);
    let Ok(mut out) = stream.try_clone() else {
        return;
    };
    let mut r = BufReader::new(stream);
    loop {
        let mut line = String::new();
        match r.read_line(&mut line) {
            Ok(0) | Err(_) => return,
            Ok(_) => {}
        }
        if line.trim().is_empty() {
            continue;
        }
        let mut len = 0usize;
        let mut chunked = false;
        let mut close = false;
        loop {
            let mut h = String::new();
            if r.read_line(&mut h).unwrap_or(0) == 0 {
                return;
            }
            let h = h.trim_end();
            if h.is_empty() {
                break;
            }
            if let Some((k, v)) = h.split_once(':') {
                let k = k.trim().to_ascii_lowercase();
                let v = v.trim();
                match k.as_str() {
                    "content-length" => len = v.parse().unwrap_or(0),
                    "transfer-encoding" => chunked = v.eq_ignore_ascii_case("chunked"),
                    "connection" => close = v.eq_ignore_ascii_case("close"),
                    "authorization" => {
                        *auth.lock().unwrap_or_else(|p| p.into_inner()) = Some(v.to_string())
                    }
                    _ => {}
                }
            }
        }
        let mut body = Vec::new();
        if chunked {
            loop {
                let mut sz = String::new();
                if r.read_line(&mut sz).unwrap_or(0) == 0 {
                    return;
                }
                let n = usize::from_str_radix(sz.trim().split(';').next().unwrap_or("0"), 16)
                    .unwrap_or(0);
                let mut chunk = vec![0; n + 2];
                if r.read_exact(&mut chunk).is_err() {
                    return;
                }
                if n == 0 {
                    break;
                }
                body.extend_from_slice(&chunk[..n]);
            }
        } else {
            body.resize(len, 0);
            if r.read_exact(&mut body).is_err() {
                return;
            }
        }
        let n = received.fetch_add(1, Ordering::SeqCst);
        let req: Value = serde_json::from_slice(&body).unwrap_or(Value::Null);
        let res = match handler(&req, n) {
            Reply::Chat { content, finish } => {
                let b =
                    serde_json::to_vec(&completion_json(&req, &content, &finish, n)).expect("JSON");
                write_response(&mut out, 200, "", &b, b.len())
            }
            Reply::Status {
                code,
                retry_after,
                body,
            } => {
                let extra = retry_after
                    .map(|v| format!("retry-after: {v}\r\n"))
                    .unwrap_or_default();
                write_response(&mut out, code, &extra, body.as_bytes(), body.len())
            }
            Reply::Stall(d) => {
                std::thread::sleep(d);
                let _ = out.shutdown(Shutdown::Both);
                return;
            }
            Reply::Truncated(content) => {
                let b =
                    serde_json::to_vec(&completion_json(&req, &content, "stop", n)).expect("JSON");
                let _ = write_response(&mut out, 200, "", &b, b.len() / 2);
                let _ = out.shutdown(Shutdown::Both);
                answered.fetch_add(1, Ordering::SeqCst);
                return;
            }
        };
        answered.fetch_add(1, Ordering::SeqCst);
        if res.is_err() || close {
            return;
        }
    }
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
        let stop = Arc::new(AtomicBool::new(false));
        let received = Arc::new(AtomicUsize::new(0));
        let answered = Arc::new(AtomicUsize::new(0));
        let auth = Arc::new(Mutex::new(None));
        let handler: Arc<Handler> = Arc::new(handler);
        let (st, rc, an, au) = (
            stop.clone(),
            received.clone(),
            answered.clone(),
            auth.clone(),
        );
        std::thread::spawn(move || {
            for conn in listener.incoming() {
                if st.load(Ordering::SeqCst) {
                    break;
                }
                let Ok(conn) = conn else { continue };
                let sh = Shared {
                    handler: handler.clone(),
                    received: rc.clone(),
                    answered: an.clone(),
                    auth: au.clone(),
                };
                std::thread::spawn(move || serve(conn, sh));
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
        let _ = TcpStream::connect(self.addr);
    }
}
