//! `serve`: the OpenAI-compatible endpoint's mechanics (schema, limits,
//! batching, the queue bound, graceful shutdown) over a scripted generator,
//! and the binary with the world's reference planner.
#![cfg(feature = "planning")]

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use corplex::lm::{FinishReason, Generation, Generator, Sampling};
use corplex::serve::{Client, ServeConfig, Server};
use serde_json::{json, Value};

/// Answers `gen:<prompt>`; blocks in `generate` while the gate is closed;
/// records every call's batch size. Tokens are whitespace-separated words.
struct Scripted {
    open: Mutex<bool>,
    cv: Condvar,
    batches: Mutex<Vec<usize>>,
    entered: AtomicUsize,
    context: usize,
}

impl Scripted {
    fn new(open: bool) -> Arc<Scripted> {
        Arc::new(Scripted {
            open: Mutex::new(open),
            cv: Condvar::new(),
            batches: Mutex::new(Vec::new()),
            entered: AtomicUsize::new(0),
            context: 64,
        })
    }
    fn release(&self) {
        *self.open.lock().unwrap() = true;
        self.cv.notify_all();
    }
}

impl Generator for Scripted {
    fn generate(
        &self,
        prompts: &[String],
        sampling: &Sampling,
    ) -> corplex::Result<Vec<Generation>> {
        self.entered.fetch_add(1, Ordering::SeqCst);
        self.batches.lock().unwrap().push(prompts.len());
        let mut open = self.open.lock().unwrap();
        while !*open {
            open = self.cv.wait(open).unwrap();
        }
        Ok(prompts
            .iter()
            .map(|p| Generation {
                text: format!("gen:{p}"),
                prompt_tokens: p.split_whitespace().count(),
                completion_tokens: 3,
                finish_reason: if sampling.max_new_tokens < 3 {
                    FinishReason::Length
                } else {
                    FinishReason::Stop
                },
            })
            .collect())
    }
    fn count_tokens(&self, text: &str) -> corplex::Result<usize> {
        Ok(text.split_whitespace().count())
    }
    fn context_len(&self) -> usize {
        self.context
    }
}

fn config() -> ServeConfig {
    ServeConfig {
        addr: "127.0.0.1:0".into(),
        model_name: "scripted".into(),
        max_requests: 16,
        max_batch: 16,
        batch_wait: Duration::from_millis(20),
        max_queue: 64,
        max_body_bytes: 2048,
        max_tokens_limit: 32,
        default_max_tokens: 16,
        grounded: false,
    }
}

fn post(server: &Server, path: &str, body: &Value) -> (u16, Value) {
    raw(server, "POST", path, body.to_string().as_bytes())
}

fn raw(server: &Server, method: &str, path: &str, body: &[u8]) -> (u16, Value) {
    let (status, bytes) = Client::new(server.addr())
        .request(method, path, body)
        .expect("request");
    let v = serde_json::from_slice(&bytes).unwrap_or_else(|e| {
        panic!(
            "{method} {path}: not JSON ({e}): {}",
            String::from_utf8_lossy(&bytes)
        )
    });
    (status, v)
}

/// Wait (up to 60 s, a hang guard, not a timing assertion) for a condition.
fn wait_for(what: &str, mut f: impl FnMut() -> bool) {
    let t = Instant::now();
    while !f() {
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "timed out waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn health(server: &Server) -> Value {
    let (s, v) = raw(server, "GET", "/health", b"");
    assert_eq!(s, 200);
    v
}

#[test]
fn completions_and_chat_follow_the_openai_schema() {
    let g = Scripted::new(true);
    let server = Server::start(g.clone(), config()).unwrap();
    let (s, v) = post(
        &server,
        "/v1/completions",
        &json!({"prompt": "hello there", "max_tokens": 8}),
    );
    assert_eq!(s, 200, "{v}");
    assert_eq!(v["object"], "text_completion");
    assert_eq!(v["model"], "scripted");
    assert!(v["id"].as_str().unwrap().starts_with("cmpl-"));
    assert!(v["created"].as_u64().unwrap() > 0);
    assert_eq!(v["choices"][0]["index"], 0);
    assert_eq!(v["choices"][0]["text"], "gen:hello there");
    assert_eq!(v["choices"][0]["finish_reason"], "stop");
    assert_eq!(v["usage"]["prompt_tokens"], 2);
    assert_eq!(v["usage"]["completion_tokens"], 3);
    assert_eq!(v["usage"]["total_tokens"], 5);

    // A list of prompts: one choice each, in order.
    let (s, v) = post(&server, "/v1/completions", &json!({"prompt": ["a", "b c"]}));
    assert_eq!(s, 200);
    assert_eq!(v["choices"][0]["text"], "gen:a");
    assert_eq!(v["choices"][1]["text"], "gen:b c");
    assert_eq!(v["choices"][1]["index"], 1);

    // Stop strings cut the text.
    let (_, v) = post(
        &server,
        "/v1/completions",
        &json!({"prompt": "x STOP y", "stop": ["STOP"]}),
    );
    assert_eq!(v["choices"][0]["text"], "gen:x ");
    // Length as the finish reason.
    let (_, v) = post(
        &server,
        "/v1/completions",
        &json!({"prompt": "x", "max_tokens": 2}),
    );
    assert_eq!(v["choices"][0]["finish_reason"], "length");

    // Chat: the last user message with an objects list becomes the planner prompt.
    let (s, v) = post(
        &server,
        "/v1/chat/completions",
        &json!({"model": "any", "messages": [
            {"role": "system", "content": "You plan."},
            {"role": "user", "content": "Put the red cube in the blue bowl."}],
            "objects": ["Red cube", "Blue bowl"]}),
    );
    assert_eq!(s, 200, "{v}");
    assert_eq!(v["object"], "chat.completion");
    assert!(v["id"].as_str().unwrap().starts_with("chatcmpl-"));
    assert_eq!(v["choices"][0]["message"]["role"], "assistant");
    let want = corplex::cost::prompt_text(
        &["Red cube".into(), "Blue bowl".into()],
        "Put the red cube in the blue bowl.",
    );
    assert_eq!(v["choices"][0]["message"]["content"], format!("gen:{want}"));
    // A study-style user message is rewritten into the same prompt.
    let (_, v2) = post(
        &server,
        "/v1/chat/completions",
        &json!({"messages": [{"role": "user", "content":
            "Objects= ['Red cube', 'Blue bowl']\nCommand= Put the red cube in the blue bowl.\nAction Step= "}]}),
    );
    assert_eq!(
        v2["choices"][0]["message"]["content"],
        format!("gen:{want}")
    );

    let (s, v) = raw(&server, "GET", "/v1/models", b"");
    assert_eq!(s, 200);
    assert_eq!(v["data"][0]["id"], "scripted");
    let h = health(&server);
    assert_eq!(h["status"], "ok");
    assert_eq!(h["completed"], 6);
    server.shutdown();
}

#[test]
fn limits_answer_openai_style_errors() {
    let g = Scripted::new(true);
    let server = Server::start(g.clone(), config()).unwrap();
    let err = |(s, v): (u16, Value), status: u16, param: Option<&str>| {
        assert_eq!(s, status, "{v}");
        assert!(
            v["error"]["message"]
                .as_str()
                .is_some_and(|m| !m.is_empty()),
            "{v}"
        );
        assert!(v["error"]["type"].is_string());
        if let Some(p) = param {
            assert_eq!(v["error"]["param"], p, "{v}");
        }
    };
    let big = json!({"prompt": "x".repeat(4000)});
    err(post(&server, "/v1/completions", &big), 413, None);
    err(
        post(
            &server,
            "/v1/completions",
            &json!({"prompt": "x", "max_tokens": 33}),
        ),
        400,
        Some("max_tokens"),
    );
    err(
        post(
            &server,
            "/v1/completions",
            &json!({"prompt": "x", "max_tokens": 0}),
        ),
        400,
        Some("max_tokens"),
    );
    // 40 prompt tokens + 30 new tokens exceed the 64-token context.
    let long = vec!["w"; 40].join(" ");
    err(
        post(
            &server,
            "/v1/completions",
            &json!({"prompt": long, "max_tokens": 30}),
        ),
        400,
        Some("max_tokens"),
    );
    err(
        raw(&server, "POST", "/v1/completions", b"{not json"),
        400,
        None,
    );
    err(
        post(&server, "/v1/completions", &json!({"max_tokens": 3})),
        400,
        Some("prompt"),
    );
    err(
        post(
            &server,
            "/v1/completions",
            &json!({"prompt": "x", "stream": true}),
        ),
        400,
        Some("stream"),
    );
    err(
        post(
            &server,
            "/v1/chat/completions",
            &json!({"messages": [{"role": "system", "content": "x"}]}),
        ),
        400,
        Some("messages"),
    );
    err(
        post(
            &server,
            "/v1/completions",
            &json!({"prompt": "x", "temperature": -1}),
        ),
        400,
        Some("temperature"),
    );
    err(raw(&server, "GET", "/v1/completions", b""), 405, None);
    err(raw(&server, "GET", "/nope", b""), 404, None);
    // None of these reached the generator.
    assert!(g.batches.lock().unwrap().is_empty());
    assert_eq!(health(&server)["rejected"], 11);
    server.shutdown();
}

#[test]
fn concurrent_requests_are_batched_into_one_generator_call() {
    let g = Scripted::new(false);
    let server = Arc::new(Server::start(g.clone(), config()).unwrap());
    let send = |i: usize| {
        let s = Arc::clone(&server);
        std::thread::spawn(move || post(&s, "/v1/completions", &json!({"prompt": format!("p{i}")})))
    };
    // The first request occupies the generator...
    let first = send(0);
    wait_for("the first call", || g.entered.load(Ordering::SeqCst) == 1);
    // ...while five more queue up behind it.
    let rest: Vec<_> = (1..=5).map(send).collect();
    wait_for("five queued", || health(&server)["queued"] == 5);
    g.release();
    let (s, v) = first.join().unwrap();
    assert_eq!((s, v["choices"][0]["text"].as_str()), (200, Some("gen:p0")));
    for (i, h) in rest.into_iter().enumerate() {
        let (s, v) = h.join().unwrap();
        assert_eq!(s, 200);
        // Each request gets its own completion back out of the batch.
        assert_eq!(v["choices"][0]["text"], format!("gen:p{}", i + 1));
    }
    assert_eq!(*g.batches.lock().unwrap(), vec![1, 5]);
    assert_eq!(health(&server)["largest_batch"], 5);
    Arc::try_unwrap(server).ok().unwrap().shutdown();
}

#[test]
fn a_full_queue_answers_503() {
    let g = Scripted::new(false);
    let cfg = ServeConfig {
        max_queue: 2,
        ..config()
    };
    let server = Arc::new(Server::start(g.clone(), cfg).unwrap());
    let send = |p: &str| {
        let s = Arc::clone(&server);
        let p = p.to_string();
        std::thread::spawn(move || post(&s, "/v1/completions", &json!({"prompt": p})))
    };
    let a = send("a");
    wait_for("the first call", || g.entered.load(Ordering::SeqCst) == 1);
    let b = send("b");
    let c = send("c");
    wait_for("two queued", || health(&server)["queued"] == 2);
    let (s, v) = post(&server, "/v1/completions", &json!({"prompt": "d"}));
    assert_eq!(s, 503, "{v}");
    assert_eq!(v["error"]["type"], "overloaded");
    g.release();
    for h in [a, b, c] {
        assert_eq!(h.join().unwrap().0, 200);
    }
    Arc::try_unwrap(server).ok().unwrap().shutdown();
}

#[test]
fn shutdown_answers_accepted_requests_then_closes() {
    let g = Scripted::new(false);
    let server = Server::start(g.clone(), config()).unwrap();
    let addr = server.addr();
    let inflight = std::thread::spawn(move || {
        Client::new(addr).request(
            "POST",
            "/v1/completions",
            json!({"prompt": "last"}).to_string().as_bytes(),
        )
    });
    wait_for("the call", || g.entered.load(Ordering::SeqCst) == 1);
    let stopper = std::thread::spawn(move || server.shutdown());
    // Shutdown waits for the request in the generator.
    std::thread::sleep(Duration::from_millis(100));
    assert!(!stopper.is_finished());
    g.release();
    stopper.join().unwrap();
    let (s, body) = inflight.join().unwrap().unwrap();
    assert_eq!(s, 200);
    let v: Value = serde_json::from_slice(&body).unwrap();
    assert_eq!(v["choices"][0]["text"], "gen:last");
    // The socket is closed.
    assert!(std::net::TcpStream::connect(addr).is_err());
}

#[test]
fn load_generator_reports_every_request() {
    let g = Scripted::new(true);
    let server = Server::start(g.clone(), config()).unwrap();
    let bodies = vec![
        json!({"prompt": "one"}).to_string().into_bytes(),
        json!({"prompt": "two words"}).to_string().into_bytes(),
    ];
    let r = corplex::serve::load(server.addr(), "/v1/completions", &bodies, 4, 60);
    assert_eq!(r.requests, 60);
    assert_eq!(r.errors, 0);
    assert_eq!(r.completion_tokens, 180);
    assert!(r.p50_ms <= r.p99_ms && r.p99_ms <= r.max_ms);
    let total: usize = g.batches.lock().unwrap().iter().sum();
    assert_eq!(total, 60);
    // Errors are counted, not hidden.
    let bad = vec![json!({"prompt": "x", "max_tokens": 999})
        .to_string()
        .into_bytes()];
    let r = corplex::serve::load(server.addr(), "/v1/completions", &bad, 2, 10);
    assert_eq!(r.errors, 10);
    server.shutdown();
}

#[test]
fn binary_serves_the_oracle_and_stops_on_sigterm() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_corplex"))
        .args(["serve", "--oracle", "--addr", "127.0.0.1:0"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    err.read_line(&mut line).unwrap();
    let addr: std::net::SocketAddr = line
        .trim()
        .rsplit("http://")
        .next()
        .unwrap()
        .parse()
        .unwrap_or_else(|e| panic!("no address in {line:?}: {e}"));
    let body = json!({"prompt": corplex::cost::prompt_text(
        &["Green cube".into(), "Red bowl".into(), "Blue star block".into()],
        "Put the green cube in the red bowl.")});
    let (s, b) = Client::new(addr)
        .request("POST", "/v1/completions", body.to_string().as_bytes())
        .unwrap();
    assert_eq!(s, 200);
    let v: Value = serde_json::from_slice(&b).unwrap();
    assert_eq!(
        v["choices"][0]["text"],
        "Step 1. PICK up the GREEN CUBE. (ACTION: PICK | TARGET: GREEN CUBE)\nStep 2. PLACE the green cube in the RED BOWL. (ACTION: PLACE | TARGET: RED BOWL)"
    );
    let st = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    let status = child.wait().unwrap();
    assert!(status.success(), "{status:?}");
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut err, &mut rest).unwrap();
    assert!(rest.contains("shut down"), "{rest}");

    let out = common::corplex(&["serve", "--oracle", "--addr", "0.0.0.0:0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--allow-remote"));
}

#[test]
fn requests_past_the_limit_get_503() {
    // tiny_http keeps its connections to itself: the limit is on completion
    // requests being handled, not on connections.
    let g = Scripted::new(false);
    let cfg = ServeConfig {
        max_requests: 1,
        ..config()
    };
    let server = Arc::new(Server::start(g.clone(), cfg).unwrap());
    // A request in the generator holds the only slot...
    let first = {
        let s = Arc::clone(&server);
        std::thread::spawn(move || post(&s, "/v1/completions", &json!({"prompt": "a"})))
    };
    wait_for("the first call", || g.entered.load(Ordering::SeqCst) == 1);
    // ...so a second one is turned away, while /health still answers.
    let (s, v) = post(
        &server,
        "/v1/chat/completions",
        &json!({"messages": [
        {"role": "user", "content": "b"}]}),
    );
    assert_eq!(s, 503, "{v}");
    assert_eq!(v["error"]["type"], "overloaded");
    let h = health(&server);
    assert_eq!(
        (h["open_requests"].as_u64(), h["rejected"].as_u64()),
        (Some(1), Some(1))
    );
    g.release();
    let (s, v) = first.join().unwrap();
    assert_eq!((s, v["choices"][0]["text"].as_str()), (200, Some("gen:a")));
    // The slot is free again, on a kept-alive connection too.
    let mut c = Client::new(server.addr());
    for _ in 0..2 {
        let (s, _) = c
            .request(
                "POST",
                "/v1/completions",
                json!({"prompt": "c"}).to_string().as_bytes(),
            )
            .unwrap();
        assert_eq!(s, 200);
    }
    assert_eq!(health(&server)["open_requests"], 0);
    Arc::try_unwrap(server).ok().unwrap().shutdown();
}

#[test]
fn a_huge_claimed_body_neither_crashes_nor_blocks_the_server() {
    use std::io::{Read, Write};
    let g = Scripted::new(true);
    let server = Server::start(g, config()).unwrap();
    // A terabyte claimed, a few bytes sent: the server must not try to
    // allocate or read what is claimed.
    let mut s = std::net::TcpStream::connect(server.addr()).unwrap();
    s.write_all(b"POST /v1/completions HTTP/1.1\r\nHost: x\r\nContent-Length: 1000000000000\r\n\r\n{\"prompt\"")
        .unwrap();
    s.set_read_timeout(Some(Duration::from_millis(300)))
        .unwrap();
    let mut buf = [0u8; 256];
    assert!(s.read(&mut buf).is_err(), "answered a 1 TB body");
    // A claimed body over the limit but small enough to read away: 413.
    let mut s2 = std::net::TcpStream::connect(server.addr()).unwrap();
    let body = vec![b' '; 5000];
    s2.write_all(b"POST /v1/completions HTTP/1.1\r\nHost: x\r\nContent-Length: 5000\r\n\r\n")
        .unwrap();
    s2.write_all(&body).unwrap();
    s2.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    let n = s2.read(&mut buf).unwrap();
    assert!(
        buf[..n].starts_with(b"HTTP/1.1 413"),
        "{}",
        String::from_utf8_lossy(&buf[..n])
    );
    // The server goes on.
    let h = health(&server);
    assert_eq!(h["status"], "ok");
    assert_eq!(h["rejected"], 2);
    server.shutdown();
}
