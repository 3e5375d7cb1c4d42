//! The chat-completions client: one blocking `ureq` agent (keep-alive
//! pool, rustls), a per-request timeout, retries with exponential backoff
//! and jitter on 408/409/425/429/5xx and transport errors (honouring
//! `Retry-After` seconds), and a requests-per-minute limiter shared by all
//! workers. The API key is sent only as a header; it is never logged or
//! written.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde::Serialize;
use serde_json::Value;

use crate::error::{Error, Result};

/// The OpenAI API.
pub const DEFAULT_BASE_URL: &str = "https://api.openai.com/v1";

/// Client settings.
#[derive(Debug, Clone)]
pub struct ClientConfig {
    /// Base URL; `/chat/completions` is appended.
    pub base_url: String,
    /// Bearer token (from the environment).
    pub api_key: Option<String>,
    /// Whole-request timeout.
    pub timeout: Duration,
    /// Retries after the first attempt.
    pub retries: u32,
    /// First backoff delay.
    pub retry_base: Duration,
    /// Longest backoff delay (and longest honoured `Retry-After`).
    pub retry_max: Duration,
    /// Requests per minute (None: unlimited).
    pub rpm: Option<u32>,
    /// Connections kept alive (the worker count).
    pub concurrency: usize,
}

/// A successful answer.
#[derive(Debug, Clone)]
pub struct Reply {
    /// The response JSON.
    pub body: Value,
    /// Attempts made (1 = no retry).
    pub attempts: u32,
}

/// A request that did not succeed.
#[derive(Debug, Clone)]
pub struct Failure {
    /// What went wrong on the last attempt.
    pub message: String,
    /// Attempts made.
    pub attempts: u32,
    /// Retrying other requests is pointless (401, 403, 404: bad key, model or URL).
    pub fatal: bool,
}

/// Requests-per-minute limit (GCRA: evenly spaced starts).
#[derive(Debug)]
struct Limiter {
    interval: Duration,
    next: Mutex<Instant>,
}

impl Limiter {
    fn acquire(&self) {
        let wait = {
            let mut next = self.next.lock().unwrap_or_else(|p| p.into_inner());
            let now = Instant::now();
            let t = (*next).max(now);
            *next = t + self.interval;
            t - now
        };
        if !wait.is_zero() {
            std::thread::sleep(wait);
        }
    }
}

/// The client.
#[derive(Debug, Clone)]
pub struct Client {
    agent: ureq::Agent,
    url: String,
    auth: Option<String>,
    cfg: ClientConfig,
    limiter: Option<Arc<Limiter>>,
}

/// Parse `Retry-After` (delay in seconds; HTTP dates are not honoured).
pub fn retry_after(v: &str) -> Option<Duration> {
    let s: f64 = v.trim().parse().ok()?;
    (s.is_finite() && s >= 0.0).then(|| Duration::from_secs_f64(s))
}

/// Backoff before retry `attempt` (0-based): exponential from `base`, capped
/// at `max`, with "equal jitter" (half fixed, half uniform from `u` in [0,1)).
pub fn backoff(attempt: u32, base: Duration, max: Duration, u: f64) -> Duration {
    let exp = base.saturating_mul(1u32 << attempt.min(20)).min(max);
    exp / 2 + exp.mul_f64(u.clamp(0.0, 1.0) / 2.0)
}

fn splitmix(x: &mut u64) -> f64 {
    *x = x.wrapping_add(0x9e3779b97f4a7c15);
    let mut z = *x;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d049bb133111eb);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

fn retryable(status: u16) -> bool {
    matches!(status, 408 | 409 | 425 | 429) || (500..600).contains(&status)
}

impl Client {
    /// A client for `cfg`.
    pub fn new(cfg: ClientConfig) -> Result<Client> {
        let base = cfg.base_url.trim_end_matches('/');
        if !(base.starts_with("http://") || base.starts_with("https://")) {
            return Err(Error::Usage(format!(
                "--base-url {base:?}: expected http:// or https://"
            )));
        }
        let url = if base.ends_with("/chat/completions") {
            base.to_string()
        } else {
            format!("{base}/chat/completions")
        };
        // ring rather than aws-lc-rs: no cmake/C toolchain needed to build.
        #[allow(deprecated)]
        let ring = rustls::crypto::ring::default_provider();
        let tls = ureq::tls::TlsConfig::builder()
            .provider(ureq::tls::TlsProvider::Rustls)
            .unversioned_rustls_crypto_provider(Arc::new(ring))
            .build();
        let n = cfg.concurrency.max(1) * 2;
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .timeout_global(Some(cfg.timeout))
            .max_idle_connections(n)
            .max_idle_connections_per_host(n)
            .tls_config(tls)
            .user_agent(concat!("corplex/", env!("CARGO_PKG_VERSION")))
            .build()
            .into();
        let limiter = cfg.rpm.filter(|&r| r > 0).map(|r| {
            Arc::new(Limiter {
                interval: Duration::from_secs_f64(60.0 / f64::from(r)),
                next: Mutex::new(Instant::now()),
            })
        });
        Ok(Client {
            agent,
            url,
            auth: cfg.api_key.as_ref().map(|k| format!("Bearer {k}")),
            cfg,
            limiter,
        })
    }

    /// Retries after the first attempt.
    pub fn retries(&self) -> u32 {
        self.cfg.retries
    }

    /// The endpoint.
    pub fn url(&self) -> &str {
        &self.url
    }

    fn once(
        &self,
        body: &[u8],
    ) -> std::result::Result<Value, (String, bool, Option<Duration>, bool)> {
        // (message, retryable, retry-after, fatal)
        let mut req = self
            .agent
            .post(&self.url)
            .header("content-type", "application/json");
        if let Some(a) = &self.auth {
            req = req.header("authorization", a);
        }
        let mut resp = match req.send(body) {
            Ok(r) => r,
            Err(e) => {
                let fatal = matches!(e, ureq::Error::BadUri(_));
                return Err((format!("transport: {e}"), !fatal, None, fatal));
            }
        };
        let status = resp.status().as_u16();
        let ra = resp
            .headers()
            .get("retry-after")
            .and_then(|v| v.to_str().ok())
            .and_then(retry_after);
        let text = resp
            .body_mut()
            .with_config()
            .limit(64 << 20)
            .read_to_string();
        let text = match text {
            Ok(t) => t,
            Err(e) => return Err((format!("HTTP {status}: reading body: {e}"), true, ra, false)),
        };
        if status != 200 {
            let snippet: String = text.chars().take(200).collect();
            let fatal = matches!(status, 401 | 403 | 404);
            return Err((
                format!("HTTP {status}: {snippet}"),
                retryable(status),
                ra,
                fatal,
            ));
        }
        match serde_json::from_str::<Value>(&text) {
            Ok(v) if v.get("choices").is_some() => Ok(v),
            Ok(_) => Err(("HTTP 200 without `choices`".into(), true, None, false)),
            Err(e) => Err((
                format!("HTTP 200 with malformed JSON: {e}"),
                true,
                None,
                false,
            )),
        }
    }

    /// Send one chat-completions body, retrying as configured. `jitter` seeds
    /// the backoff jitter (it never affects what is generated).
    pub fn chat(&self, body: &[u8], jitter: u64) -> std::result::Result<Reply, Failure> {
        let mut state = jitter;
        let mut attempt = 0;
        loop {
            if let Some(l) = &self.limiter {
                l.acquire();
            }
            attempt += 1;
            match self.once(body) {
                Ok(v) => {
                    return Ok(Reply {
                        body: v,
                        attempts: attempt,
                    })
                }
                Err((message, retry, ra, fatal)) => {
                    if !retry || attempt > self.cfg.retries {
                        return Err(Failure {
                            message,
                            attempts: attempt,
                            fatal,
                        });
                    }
                    let wait = match ra {
                        Some(d) => d.min(self.cfg.retry_max),
                        None => backoff(
                            attempt - 1,
                            self.cfg.retry_base,
                            self.cfg.retry_max,
                            splitmix(&mut state),
                        ),
                    };
                    std::thread::sleep(wait);
                }
            }
        }
    }
}

/// Token counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Usage {
    /// Prompt tokens.
    pub prompt_tokens: u64,
    /// Completion tokens.
    pub completion_tokens: u64,
}

impl Usage {
    /// The `usage` object of a response (zeros when absent).
    pub fn of(body: &Value) -> Usage {
        let u = &body["usage"];
        Usage {
            prompt_tokens: u["prompt_tokens"].as_u64().unwrap_or(0),
            completion_tokens: u["completion_tokens"].as_u64().unwrap_or(0),
        }
    }
}

/// Prices in dollars per million tokens (input, output).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Prices {
    /// Per 1M prompt tokens.
    pub input: f64,
    /// Per 1M completion tokens.
    pub output: f64,
}

/// List prices by model-name prefix (longest prefix wins); unknown models
/// (local servers) cost nothing unless `--price-in/--price-out` say otherwise.
pub fn prices_for(model: &str) -> Prices {
    const TABLE: [(&str, f64, f64); 10] = [
        ("gpt-4o-mini", 0.15, 0.60),
        ("gpt-4o", 2.50, 10.00),
        ("gpt-4.1-nano", 0.10, 0.40),
        ("gpt-4.1-mini", 0.40, 1.60),
        ("gpt-4.1", 2.00, 8.00),
        ("gpt-4-turbo", 10.00, 30.00),
        ("gpt-4", 30.00, 60.00),
        ("gpt-3.5-turbo", 0.50, 1.50),
        ("o4-mini", 1.10, 4.40),
        ("o3-mini", 1.10, 4.40),
    ];
    TABLE
        .iter()
        .filter(|(p, _, _)| model.starts_with(p))
        .max_by_key(|(p, _, _)| p.len())
        .map(|&(_, i, o)| Prices {
            input: i,
            output: o,
        })
        .unwrap_or_default()
}

impl Prices {
    /// Dollars for a usage.
    pub fn cost(&self, u: Usage) -> f64 {
        (u.prompt_tokens as f64 * self.input + u.completion_tokens as f64 * self.output) / 1e6
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_grows_and_caps() {
        let b = Duration::from_millis(100);
        let m = Duration::from_secs(2);
        assert_eq!(backoff(0, b, m, 0.0), Duration::from_millis(50));
        assert_eq!(backoff(0, b, m, 1.0), Duration::from_millis(100));
        assert_eq!(backoff(3, b, m, 1.0), Duration::from_millis(800));
        assert_eq!(backoff(10, b, m, 1.0), m);
        assert_eq!(retry_after(" 3 "), Some(Duration::from_secs(3)));
        assert_eq!(retry_after("Wed, 21 Oct 2015 07:28:00 GMT"), None);
    }

    #[test]
    fn price_prefixes() {
        assert_eq!(prices_for("gpt-4o-mini-2024-07-18").input, 0.15);
        assert_eq!(prices_for("gpt-4o-2024").input, 2.50);
        assert_eq!(prices_for("llama3").input, 0.0);
        let p = prices_for("gpt-4o-mini");
        let c = p.cost(Usage {
            prompt_tokens: 1_000_000,
            completion_tokens: 1_000_000,
        });
        assert!((c - 0.75).abs() < 1e-9);
    }
}
