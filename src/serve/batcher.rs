//! The batcher: one thread takes queued [`Job`]s, gathers up to
//! `max_batch` prompts (waiting up to `batch_wait` once it has one), calls
//! [`Generator::generate`] once per batch and distinct sampling setting and
//! hands each job its completions. [`submit`] queues a job (a full queue:
//! 503) and waits for its answer.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError, SyncSender, TryRecvError, TrySendError};
use std::time::{Duration, Instant};

use super::openai::Reject;
use crate::lm::{Generation, Generator, Sampling};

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

/// One request's prompts, queued for the batcher.
pub(super) struct Job {
    pub(super) prompts: Vec<String>,
    pub(super) sampling: Sampling,
    pub(super) reply: mpsc::Sender<std::result::Result<Vec<Generation>, String>>,
}

/// Answer queued jobs until every sender of the queue is gone: gather up to
/// `max_batch` prompts for up to `wait` after the first, then call the
/// generator once per distinct sampling setting.
pub(super) fn batch_loop(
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

/// Queue the prompts of one request and wait for their completions (in
/// order). A full queue answers 503 at once.
pub(super) fn submit(
    queue: &SyncSender<Job>,
    stats: &Stats,
    max_queue: usize,
    prompts: Vec<String>,
    sampling: Sampling,
) -> std::result::Result<Vec<Generation>, Reject> {
    let (tx, rx) = mpsc::channel();
    let job = Job {
        prompts,
        sampling,
        reply: tx,
    };
    stats.queued.fetch_add(1, Ordering::SeqCst);
    if let Err(e) = queue.try_send(job) {
        stats.queued.fetch_sub(1, Ordering::SeqCst);
        return Err(Reject {
            status: 503,
            kind: "overloaded",
            param: None,
            message: match e {
                TrySendError::Full(_) => {
                    format!("the queue is full ({max_queue} requests waiting); retry later")
                }
                TrySendError::Disconnected(_) => "the server is shutting down".into(),
            },
        });
    }
    rx.recv()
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
        })
}
