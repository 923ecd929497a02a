//! A bounded single-slot handover between two threads, "latest wins", with buffer recycling.
//!
//! Three buffers circulate per slot: the producer's (being written), the slot's (the newest
//! finished item, or a spent buffer) and the consumer's (being read). [`Slot::put`] swaps the
//! producer's buffer with the slot's; [`Slot::take`] swaps the slot's with the consumer's. Items
//! are never copied and nothing is allocated after the buffers exist.
//!
//! When the producer puts while the previous item was not taken, that item is overwritten (the
//! producer gets back the stale one as its next buffer) and counted in [`Slot::drops`]: a slow
//! consumer drops stale frames instead of queueing latency. In *lossless* mode `put` waits until
//! the consumer took the previous item instead (offline processing, the demo, tests).
//!
//! Either side may [`close`](Slot::close) the slot: `put` then refuses, and `take` delivers the
//! item still waiting (the drain) before it reports the end. An optional [`Bell`] shared by several
//! slots wakes a consumer that reads more than one slot.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

/// A wake-up shared by the slots one consumer reads.
#[derive(Debug, Default)]
pub struct Bell {
    rung: Mutex<bool>,
    cv: Condvar,
}

impl Bell {
    /// A new bell, not rung.
    pub fn new() -> Arc<Self> {
        Arc::new(Self::default())
    }

    /// Wake the waiter.
    pub fn ring(&self) {
        *lock(&self.rung) = true;
        self.cv.notify_all();
    }

    /// Wait until rung (returns at once if it was rung since the last wait) or `timeout`.
    pub fn wait(&self, timeout: Duration) {
        let g = lock(&self.rung);
        let (mut g, _) = self
            .cv
            .wait_timeout_while(g, timeout, |r| !*r)
            .unwrap_or_else(|e| e.into_inner());
        *g = false;
    }
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panicking stage thread must not take the others down with a poisoned lock.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

#[derive(Debug)]
struct State<T> {
    item: T,
    fresh: bool,
    closed: bool,
}

/// What [`Slot::take`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Take {
    /// A new item was swapped into the consumer's buffer.
    Item,
    /// Nothing arrived within the timeout.
    Empty,
    /// The slot is closed and drained.
    Closed,
}

/// A latest-wins slot holding one buffer of `T`.
#[derive(Debug)]
pub struct Slot<T> {
    state: Mutex<State<T>>,
    cv: Condvar,
    lossless: bool,
    drops: AtomicU64,
    puts: AtomicU64,
    bell: Option<Arc<Bell>>,
}

impl<T> Slot<T> {
    /// A slot holding `spare` (the third buffer) as its initial, not fresh, content.
    pub fn new(spare: T, lossless: bool, bell: Option<Arc<Bell>>) -> Self {
        Self {
            state: Mutex::new(State {
                item: spare,
                fresh: false,
                closed: false,
            }),
            cv: Condvar::new(),
            lossless,
            drops: AtomicU64::new(0),
            puts: AtomicU64::new(0),
            bell,
        }
    }

    /// Hand `buf` over: it becomes the slot's item and `buf` receives the slot's previous buffer
    /// (a stale item when the consumer did not take it: counted as a drop). In lossless mode waits
    /// for the consumer first. Returns `false` (and keeps `buf`) when the slot is closed.
    pub fn put(&self, buf: &mut T) -> bool {
        let mut g = lock(&self.state);
        if self.lossless {
            g = self
                .cv
                .wait_while(g, |s| s.fresh && !s.closed)
                .unwrap_or_else(|e| e.into_inner());
        }
        if g.closed {
            return false;
        }
        if g.fresh {
            self.drops.fetch_add(1, Ordering::Relaxed);
        }
        std::mem::swap(&mut g.item, buf);
        g.fresh = true;
        self.puts.fetch_add(1, Ordering::Relaxed);
        drop(g);
        self.cv.notify_all();
        if let Some(b) = &self.bell {
            b.ring();
        }
        true
    }

    /// Swap the newest item into `buf` (the consumer's spent buffer goes back to the slot), waiting
    /// up to `timeout`.
    pub fn take(&self, buf: &mut T, timeout: Duration) -> Take {
        let g = lock(&self.state);
        let (mut g, _) = self
            .cv
            .wait_timeout_while(g, timeout, |s| !s.fresh && !s.closed)
            .unwrap_or_else(|e| e.into_inner());
        if g.fresh {
            std::mem::swap(&mut g.item, buf);
            g.fresh = false;
            drop(g);
            self.cv.notify_all();
            Take::Item
        } else if g.closed {
            Take::Closed
        } else {
            Take::Empty
        }
    }

    /// [`take`](Self::take) without waiting.
    pub fn try_take(&self, buf: &mut T) -> Take {
        self.take(buf, Duration::ZERO)
    }

    /// Close the slot (either side): `put` refuses from now on; an item still waiting is delivered.
    pub fn close(&self) {
        lock(&self.state).closed = true;
        self.cv.notify_all();
        if let Some(b) = &self.bell {
            b.ring();
        }
    }

    /// Whether the slot was closed.
    pub fn is_closed(&self) -> bool {
        lock(&self.state).closed
    }

    /// Items overwritten before the consumer took them, since creation.
    pub fn drops(&self) -> u64 {
        self.drops.load(Ordering::Relaxed)
    }

    /// Items put since creation.
    pub fn puts(&self) -> u64 {
        self.puts.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latest_wins_and_drops_are_counted() {
        let s = Slot::new(0u32, false, None);
        let mut p = 1;
        assert!(s.put(&mut p));
        assert_eq!(p, 0); // got the spare back
        p = 2;
        assert!(s.put(&mut p));
        assert_eq!(p, 1); // the stale item came back to the producer
        assert_eq!(s.drops(), 1);
        let mut c = 9;
        assert_eq!(s.try_take(&mut c), Take::Item);
        assert_eq!(c, 2);
        assert_eq!(s.try_take(&mut c), Take::Empty);
        assert_eq!(s.drops(), 1);
    }

    #[test]
    fn close_drains_then_ends() {
        let s = Slot::new(0u32, false, None);
        let mut p = 5;
        s.put(&mut p);
        s.close();
        assert!(!s.put(&mut p));
        let mut c = 0;
        assert_eq!(s.take(&mut c, Duration::from_secs(1)), Take::Item);
        assert_eq!(c, 5);
        assert_eq!(s.take(&mut c, Duration::from_secs(1)), Take::Closed);
    }

    #[test]
    fn lossless_waits_for_the_consumer() {
        let s = Arc::new(Slot::new(0u64, true, None));
        let producer = {
            let s = s.clone();
            std::thread::spawn(move || {
                for i in 1..=200u64 {
                    let mut b = i;
                    assert!(s.put(&mut b));
                }
                s.close();
            })
        };
        let mut got = Vec::new();
        let mut c = 0;
        loop {
            match s.take(&mut c, Duration::from_secs(10)) {
                Take::Item => got.push(c),
                Take::Closed => break,
                Take::Empty => panic!("producer stalled"),
            }
        }
        producer.join().expect("producer");
        assert_eq!(got, (1..=200).collect::<Vec<_>>());
        assert_eq!(s.drops(), 0);
    }

    #[test]
    fn bell_wakes_a_reader_of_two_slots() {
        let bell = Bell::new();
        let a = Slot::new(0u8, false, Some(bell.clone()));
        let mut v = 3;
        a.put(&mut v);
        bell.wait(Duration::from_secs(5)); // returns at once: rung
        let mut c = 0;
        assert_eq!(a.try_take(&mut c), Take::Item);
        assert_eq!(c, 3);
    }
}
