//! The Actor's reading of words and experiences, on a thread of its own: each is a run of the
//! embedder (about 20 ms on this project's 2-core machine, docs/BENCHMARKS.md), and the
//! 100 Hz tick must never wait for one.
//!
//! The tick hands over what it has not seen read and takes back what is done, never blocking:
//! the newest words of each human (older ones still waiting are replaced, so a flood costs one
//! reading per human, not one per message) and the experience texts the tick met without an
//! embedding (kept in the embedder's own cache). The thread runs in the background
//! (`stack::service::run_this_thread_in_background`), below the tick's scheduling.

use intent::{InstructionReading, Understanding};
use std::collections::{HashMap, VecDeque};
use std::sync::mpsc;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};

/// Experience texts waiting at most; past it the oldest is dropped (the tick asks again).
const MAX_PENDING_EXPERIENCES: usize = 16;

/// Words a human said.
#[derive(Clone, Debug, PartialEq)]
pub struct Said {
    pub vehicle: u32,
    pub text: String,
    pub spoken_at_ns: u64,
}

/// Words and how they were read (`None`: the intent model could not read them).
#[derive(Debug)]
pub struct Understood {
    pub said: Said,
    pub reading: Option<InstructionReading>,
}

#[derive(Debug, Default)]
struct Queue {
    words: HashMap<u32, Said>,
    experiences: VecDeque<String>,
    stop: bool,
    /// Words replaced by newer ones from the same human before they were read.
    superseded: u64,
    /// Words from more humans than are remembered, dropped.
    crowded_out: u64,
    /// Experience texts the embedder failed on (the newest few): not asked again.
    failed: VecDeque<String>,
}

/// The tick's side of the reader.
pub struct Listener {
    queue: Arc<(Mutex<Queue>, Condvar)>,
    understood: mpsc::Receiver<Understood>,
}

fn lock(queue: &Mutex<Queue>) -> MutexGuard<'_, Queue> {
    // A poisoned lock means the reader thread panicked mid-update: the queue is still whole.
    queue.lock().unwrap_or_else(|p| p.into_inner())
}

impl Listener {
    /// Starts the reader thread in `scope`, reading with `understanding`.
    pub fn start<'scope, 'env>(
        scope: &'scope std::thread::Scope<'scope, 'env>,
        understanding: &'env Understanding,
    ) -> std::io::Result<Self> {
        let queue = Arc::new((Mutex::new(Queue::default()), Condvar::new()));
        let (done, understood) = mpsc::channel();
        let shared = Arc::clone(&queue);
        std::thread::Builder::new()
            .name("actor-reader".into())
            .spawn_scoped(scope, move || {
                read_until_stopped(&shared, understanding, &done)
            })?;
        Ok(Self { queue, understood })
    }

    /// Hands over `said` to be read: replaces words from the same human still waiting.
    pub fn hear(&self, said: Said) {
        let (queue, wake) = &*self.queue;
        let mut q = lock(queue);
        let known = q.words.contains_key(&said.vehicle);
        if !known && q.words.len() >= intent::MAX_SPEAKERS {
            q.crowded_out += 1;
            return;
        }
        if q.words.insert(said.vehicle, said).is_some() {
            q.superseded += 1;
        }
        wake.notify_one();
    }

    /// Asks for `text`'s embedding (the tick finds it in the embedder's cache later); false
    /// when the embedder already failed on it.
    pub fn embed(&self, text: &str) -> bool {
        let (queue, wake) = &*self.queue;
        let mut q = lock(queue);
        if q.failed.iter().any(|t| t == text) {
            return false;
        }
        if q.experiences.iter().any(|t| t == text) {
            return true;
        }
        if q.experiences.len() >= MAX_PENDING_EXPERIENCES {
            q.experiences.pop_front();
        }
        q.experiences.push_back(text.to_string());
        wake.notify_one();
        true
    }

    /// Everything read since the last call.
    pub fn take_understood(&self, mut each: impl FnMut(Understood)) {
        while let Ok(u) = self.understood.try_recv() {
            each(u);
        }
    }

    /// (words superseded before they were read, words crowded out).
    pub fn losses(&self) -> (u64, u64) {
        let q = lock(&self.queue.0);
        (q.superseded, q.crowded_out)
    }

    /// Stops the thread after the reading it is doing.
    pub fn stop(&self) {
        let (queue, wake) = &*self.queue;
        lock(queue).stop = true;
        wake.notify_all();
    }
}

impl Drop for Listener {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The reader thread: experiences first (the tick is retrieving with an old one meanwhile),
/// then one human's words, until told to stop.
fn read_until_stopped(
    shared: &(Mutex<Queue>, Condvar),
    understanding: &Understanding,
    done: &mpsc::Sender<Understood>,
) {
    stack::service::run_this_thread_in_background("actor-reader");
    let (queue, wake) = shared;
    loop {
        let (experience, words) = {
            let mut q = lock(queue);
            while !q.stop && q.experiences.is_empty() && q.words.is_empty() {
                q = wake.wait(q).unwrap_or_else(|p| p.into_inner());
            }
            if q.stop {
                return;
            }
            match q.experiences.pop_front() {
                Some(text) => (Some(text), None),
                None => {
                    let vehicle = q.words.keys().next().copied();
                    (None, vehicle.and_then(|v| q.words.remove(&v)))
                }
            }
        };
        if let Some(text) = experience
            && let Err(e) = understanding.embedder.embed_cached(&text)
        {
            tracing::warn!("embedding an experience: {e}");
            let mut q = lock(queue);
            if q.failed.len() >= MAX_PENDING_EXPERIENCES {
                q.failed.pop_front();
            }
            q.failed.push_back(text);
        }
        if let Some(said) = words {
            let reading = understanding
                .model
                .read(&understanding.embedder, &said.text)
                .ok();
            if done.send(Understood { said, reading }).is_err() {
                return;
            }
        }
    }
}
