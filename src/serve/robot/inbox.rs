//! What a robot has heard and not yet read: one bounded queue per sender.
//!
//! zenoh delivers every message to a callback on its own threads. A queue
//! shared by all senders lets one process that floods the network fill it,
//! and then the fleet's own messages wait or are dropped behind the flood (a
//! blocking queue stalls zenoh's receive path, and the senders' queues then
//! drop). Here each robot of the model has its own queue, and every other key
//! shares one: a full queue drops its *own* oldest message, so a flood under
//! one robot's name costs that name only, and memory stays within
//! `(robots + 1) × MAX_QUEUED_BYTES` whatever arrives.

use std::collections::{BTreeMap, VecDeque};
use std::sync::{Condvar, Mutex};
use std::time::Instant;

use super::wire::MAX_PAYLOAD;

/// Messages a sender's queue holds before its oldest gives way.
pub const MAX_QUEUED: usize = 1024;
/// Bytes a sender's queue holds before its oldest gives way.
pub const MAX_QUEUED_BYTES: usize = 2 << 20;
/// The queue of every key that does not name one of the model's robots.
const OTHER: &str = "";

/// A message as heard: its key, payload and when it arrived (a robot held to
/// a deadline judges a message by its arrival, not by when it read it).
pub type Heard = (String, Vec<u8>, Instant);

/// One sender's messages and their bytes.
#[derive(Default)]
struct SenderQueue {
    messages: VecDeque<Heard>,
    bytes: usize,
}

#[derive(Default)]
struct Queues {
    by_sender: BTreeMap<String, SenderQueue>,
    /// Messages a full queue let go of.
    overflow: u64,
    /// Payloads above the wire limit, counted and never stored.
    oversized: u64,
    /// The sender to read first next time (round robin).
    next: usize,
}

/// A bounded, per-sender inbox filled from zenoh's callback.
pub struct Inbox {
    robots: Vec<String>,
    queues: Mutex<Queues>,
    ready: Condvar,
}

/// What one read gives: messages, and what was let go of since the last read.
pub struct Mail {
    pub messages: Vec<Heard>,
    pub overflow: u64,
    pub oversized: u64,
}

impl Inbox {
    pub fn new(robots: &[String]) -> Self {
        Self {
            robots: robots.to_vec(),
            queues: Mutex::new(Queues::default()),
            ready: Condvar::new(),
        }
    }

    /// Called by zenoh for every message heard on `key`.
    pub fn put(&self, key: &str, payload: Vec<u8>) {
        let mut guard = self.queues.lock().unwrap_or_else(|e| e.into_inner());
        if payload.len() > MAX_PAYLOAD {
            guard.oversized += 1;
            return;
        }
        let sender = key.rsplit('/').next().unwrap_or(OTHER);
        let sender = if self.robots.iter().any(|r| r == sender) {
            sender
        } else {
            OTHER
        };
        let q = &mut *guard;
        let queue = q.by_sender.entry(sender.to_string()).or_default();
        queue.bytes += payload.len();
        queue
            .messages
            .push_back((key.to_string(), payload, Instant::now()));
        while queue.messages.len() > MAX_QUEUED || queue.bytes > MAX_QUEUED_BYTES {
            let (_, old, _) = queue.messages.pop_front().expect("a queued message");
            queue.bytes -= old.len();
            q.overflow += 1;
        }
        drop(guard);
        self.ready.notify_one();
    }

    /// Up to `max` messages, taken from the senders in turn; waits until
    /// `deadline` when there is none (`None`: do not wait).
    pub fn take(&self, max: usize, deadline: Option<Instant>) -> Mail {
        let mut q = self.queues.lock().unwrap_or_else(|e| e.into_inner());
        loop {
            let waiting = q.by_sender.values().any(|queue| !queue.messages.is_empty());
            match deadline {
                Some(d) if !waiting => {
                    let now = Instant::now();
                    if now >= d {
                        break;
                    }
                    q = self
                        .ready
                        .wait_timeout(q, d - now)
                        .unwrap_or_else(|e| e.into_inner())
                        .0;
                }
                _ => break,
            }
        }
        let mut messages = Vec::new();
        let senders: Vec<String> = q.by_sender.keys().cloned().collect();
        let mut empty_rounds = 0;
        let mut i = q.next;
        while messages.len() < max && !senders.is_empty() && empty_rounds < senders.len() {
            let queue = q
                .by_sender
                .get_mut(&senders[i % senders.len()])
                .expect("a sender");
            match queue.messages.pop_front() {
                Some(m) => {
                    queue.bytes -= m.1.len();
                    messages.push(m);
                    empty_rounds = 0;
                }
                None => empty_rounds += 1,
            }
            i += 1;
        }
        q.next = i % senders.len().max(1);
        let mail = Mail {
            messages,
            overflow: q.overflow,
            oversized: q.oversized,
        };
        q.overflow = 0;
        q.oversized = 0;
        mail
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flood_under_one_name_costs_that_name_only() {
        let inbox = Inbox::new(&["r0".into(), "r1".into()]);
        for i in 0..10 * MAX_QUEUED {
            inbox.put("hoi/s/embedding/r1", vec![i as u8; 10]);
        }
        inbox.put("hoi/s/embedding/r0", b"mine".to_vec());
        inbox.put("hoi/s/embedding/stranger", b"who".to_vec());
        inbox.put("hoi/s/embedding/r0", vec![0; MAX_PAYLOAD + 1]);
        let mail = inbox.take(usize::MAX, None);
        assert_eq!(mail.overflow as usize, 9 * MAX_QUEUED);
        assert_eq!(mail.oversized, 1);
        // r0's message and the stranger's survive the flood; r1 keeps its newest.
        assert!(
            mail.messages
                .iter()
                .any(|(k, p, _)| k.ends_with("/r0") && p == b"mine")
        );
        assert!(
            mail.messages
                .iter()
                .any(|(k, _, _)| k.ends_with("/stranger"))
        );
        assert_eq!(mail.messages.len(), MAX_QUEUED + 2);
        // Read in turns: the first three come from three senders.
        let inbox = Inbox::new(&["r0".into(), "r1".into()]);
        for _ in 0..5 {
            inbox.put("k/r1", vec![1]);
        }
        inbox.put("k/r0", vec![0]);
        inbox.put("k/x", vec![2]);
        let first: Vec<u8> = inbox
            .take(3, None)
            .messages
            .iter()
            .map(|m| m.1[0])
            .collect();
        let mut sorted = first.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, [0, 1, 2], "{first:?}");
    }

    #[test]
    fn a_byte_budget_bounds_big_messages_too() {
        let inbox = Inbox::new(&["r0".into()]);
        for _ in 0..200 {
            inbox.put("k/r0", vec![0; MAX_PAYLOAD]);
        }
        let mail = inbox.take(usize::MAX, None);
        let held: usize = mail.messages.iter().map(|m| m.1.len()).sum();
        assert!(held <= MAX_QUEUED_BYTES, "{held}");
        assert_eq!(mail.messages.len() as u64 + mail.overflow, 200);
    }
}
