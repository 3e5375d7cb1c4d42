//! The OpenAI schema: request bodies parsed and checked ([`parse`]), the
//! planner prompt they become ([`planner_prompt`]), and the JSON of answers
//! and errors.

use std::time::{SystemTime, UNIX_EPOCH};

use serde_json::{json, Value};

use super::http::ServeConfig;
use crate::cost::{prompt_text, SOS};
use crate::lm::{FinishReason, Generation, Generator, Sampling};

/// An HTTP error answer in the OpenAI schema.
pub(super) struct Reject {
    pub(super) status: u16,
    pub(super) kind: &'static str,
    pub(super) param: Option<&'static str>,
    pub(super) message: String,
}

impl Reject {
    /// The error body.
    pub(super) fn body(&self) -> Value {
        error_body(self.kind, self.param, &self.message)
    }
}

/// A 400 `invalid_request_error`.
pub(super) fn bad(param: Option<&'static str>, message: impl Into<String>) -> Reject {
    Reject {
        status: 400,
        kind: "invalid_request_error",
        param,
        message: message.into(),
    }
}

/// An error body in the OpenAI schema.
pub(super) fn error_body(kind: &str, param: Option<&str>, message: &str) -> Value {
    json!({"error": {"message": message, "type": kind, "param": param, "code": null}})
}

/// A checked completions request.
pub(super) struct Parsed {
    /// Planner prompts, one per choice.
    pub(super) prompts: Vec<String>,
    /// Sampling of every prompt.
    pub(super) sampling: Sampling,
    /// Stop strings that cut the texts.
    stops: Vec<String>,
    /// Prompt tokens of each prompt.
    prompt_tokens: Vec<usize>,
    /// A chat-completions request.
    chat: bool,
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

/// Parse and check a completions (`chat: false`) or chat-completions body
/// against the server's limits and the generator's context length.
pub(super) fn parse(
    body: &[u8],
    cfg: &ServeConfig,
    gen: &dyn Generator,
    chat: bool,
) -> std::result::Result<Parsed, Reject> {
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
        if texts.len() > cfg.max_batch.max(1) {
            return Err(bad(
                Some("prompt"),
                format!("at most {} prompts per request", cfg.max_batch.max(1)),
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
        None | Some(Value::Null) => cfg.default_max_tokens.min(cfg.max_tokens_limit),
        Some(x) => match x.as_u64() {
            Some(n) if n >= 1 && n as usize <= cfg.max_tokens_limit => n as usize,
            Some(n) if n >= 1 => {
                return Err(bad(
                    Some("max_tokens"),
                    format!(
                        "max_tokens is {n}; this server allows at most {}",
                        cfg.max_tokens_limit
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
        None | Some(Value::Null) => cfg.grounded,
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
    let context = gen.context_len();
    let mut prompt_tokens = Vec::with_capacity(prompts.len());
    for p in &prompts {
        let n = gen.count_tokens(p).map_err(|e| Reject {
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
    Ok(Parsed {
        prompts,
        sampling,
        stops,
        prompt_tokens,
        chat,
    })
}

/// The answer to a parsed request from its generations: `id` numbers it,
/// `model` names the model.
pub(super) fn completion_json(p: &Parsed, gens: Vec<Generation>, id: u64, model: &str) -> Value {
    let (chat, stops, prompt_tokens) = (p.chat, &p.stops, &p.prompt_tokens);
    let created = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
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
    json!({
        "id": if chat { format!("chatcmpl-{id}") } else { format!("cmpl-{id}") },
        "object": if chat { "chat.completion" } else { "text_completion" },
        "created": created,
        "model": model,
        "choices": choices,
        "usage": {"prompt_tokens": ptok, "completion_tokens": ctok, "total_tokens": ptok + ctok},
    })
}
