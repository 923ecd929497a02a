//! A persistent intra-op thread pool for the kernels' callers: `threads - 1` worker threads
//! created once ([`ThreadPool::new`], at engine build), work handed over without allocating
//! (fork-join on fixed workers: a job is a borrowed closure and an index written into the
//! worker's slot; workers and the waiting caller spin briefly, then park).
//!
//! Use: [`ThreadPool::install`] makes the pool the calling thread's *team* for the duration of
//! a closure; inside it [`run`] splits work over the team and [`join`] runs two closures on two
//! halves of the team (each half is then the team of the thread that runs it, so nested
//! [`run`] calls use only that half). While a task of [`run`] executes, its thread has a team of
//! one: nested [`run`] calls run inline. Outside [`install`] there is no team:
//! [`current_threads`] returns `None` and [`run`] runs every task on the caller.
//!
//! A panic in a task is caught on the worker, the caller waits for every task, then panics.
//!
//! Subnormal floats are flushed to zero on the workers (for their whole life) and on the caller
//! inside [`ThreadPool::install`] (restored afterwards): they made the engine's head 2.6x slower
//! on Intel cores ([`crate::util::fpu`]; `MOSTS_DENORMALS=ieee` keeps them).

use std::cell::{Cell, UnsafeCell};
use std::fmt;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::thread::{self, JoinHandle, Thread};

/// A task: called with its index.
type Task = dyn Fn(usize) + Sync;

/// Busy-wait iterations (`spin_loop` hints, roughly 50-150 us on current x86) before a worker
/// or the waiting caller parks: layers follow each other within microseconds, and a park /
/// unpark round trip costs tens of microseconds.
const SPIN: usize = 1 << 11;

/// One worker's mailbox.
struct Slot {
    /// Generation of the last job posted (bumped by the poster after writing `job`, `waiter`).
    posted: AtomicUsize,
    /// Generation of the last job finished (stored by the worker after running it).
    finished: AtomicUsize,
    /// The job: task (lifetime erased; the poster waits for `finished` before the borrow ends)
    /// and its index.
    job: UnsafeCell<Option<(*const Task, usize)>>,
    /// Thread to unpark when the job is finished.
    waiter: UnsafeCell<Option<Thread>>,
    /// Set when the job panicked.
    panicked: AtomicBool,
}

// SAFETY: `job` and `waiter` are written only by the one thread that posts to the slot, and only
// while the worker is idle (`finished == posted`); the worker reads them only after seeing the
// new `posted` (Acquire, pairs with the poster's Release) and before storing `finished`
// (Release, pairs with the poster's Acquire). The task pointer is to a `Sync` closure.
unsafe impl Sync for Slot {}
// SAFETY: as above; the raw pointer is only dereferenced under that protocol.
unsafe impl Send for Slot {}

struct Inner {
    slots: Box<[Slot]>,
    /// The workers' handles for unpark (set once, right after spawning).
    threads: OnceLock<Box<[Thread]>>,
    shutdown: AtomicBool,
}

/// A set of worker threads that live as long as the pool (see the module docs).
pub struct ThreadPool {
    inner: Arc<Inner>,
    handles: Vec<JoinHandle<()>>,
}

impl fmt::Debug for ThreadPool {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ThreadPool")
            .field("threads", &self.threads())
            .finish()
    }
}

impl ThreadPool {
    /// A pool for `threads` threads in all: the caller plus `threads - 1` workers (none for
    /// `threads <= 1`). Fails when the OS refuses a thread.
    pub fn new(threads: usize) -> std::io::Result<Self> {
        let workers = threads.saturating_sub(1);
        let slots = (0..workers)
            .map(|_| Slot {
                posted: AtomicUsize::new(0),
                finished: AtomicUsize::new(0),
                job: UnsafeCell::new(None),
                waiter: UnsafeCell::new(None),
                panicked: AtomicBool::new(false),
            })
            .collect();
        let inner = Arc::new(Inner {
            slots,
            threads: OnceLock::new(),
            shutdown: AtomicBool::new(false),
        });
        let mut pool = Self {
            inner: inner.clone(),
            handles: Vec::with_capacity(workers),
        };
        for i in 0..workers {
            let inner = inner.clone();
            let h = thread::Builder::new()
                .name(format!("mosts-intra-op-{i}"))
                .spawn(move || worker(&inner, i))?;
            pool.handles.push(h);
        }
        let threads = pool.handles.iter().map(|h| h.thread().clone()).collect();
        // Only set here, so it cannot be set already.
        let _ = inner.threads.set(threads);
        Ok(pool)
    }

    /// Threads in all (workers + the caller).
    pub fn threads(&self) -> usize {
        self.inner.slots.len() + 1
    }

    /// Run `f` with this pool as the calling thread's team (restored afterwards).
    pub fn install<R>(&self, f: impl FnOnce() -> R) -> R {
        let team = Team {
            inner: Arc::as_ptr(&self.inner),
            first: 0,
            workers: self.inner.slots.len(),
        };
        let _restore = Installed::new(Some(team));
        let _ftz = crate::util::fpu::FlushDenormals::new();
        f()
    }
}

impl Clone for ThreadPool {
    /// A new pool of the same size (its own threads; a pool is never shared). If the OS
    /// refuses the threads, the clone has none and runs everything on the caller.
    fn clone(&self) -> Self {
        Self::new(self.threads()).unwrap_or_else(|e| {
            log::warn!(
                "intra-op pool: cannot start {} threads: {e}",
                self.threads()
            );
            Self {
                inner: Arc::new(Inner {
                    slots: Box::new([]),
                    threads: OnceLock::new(),
                    shutdown: AtomicBool::new(false),
                }),
                handles: Vec::new(),
            }
        })
    }
}

impl Drop for ThreadPool {
    fn drop(&mut self) {
        self.inner.shutdown.store(true, Ordering::Release);
        for h in &self.handles {
            h.thread().unpark();
        }
        for h in self.handles.drain(..) {
            let _ = h.join();
        }
    }
}

fn worker(inner: &Inner, i: usize) {
    // The pool's own thread: flushed for its whole life (the guard lives until the thread ends).
    let _ftz = crate::util::fpu::FlushDenormals::new();
    let slot = &inner.slots[i];
    let mut seen = 0;
    loop {
        let mut spins = 0;
        loop {
            let p = slot.posted.load(Ordering::Acquire);
            if p != seen {
                seen = p;
                break;
            }
            if inner.shutdown.load(Ordering::Acquire) {
                return;
            }
            if spins < SPIN {
                spins += 1;
                std::hint::spin_loop();
            } else {
                thread::park();
            }
        }
        // SAFETY: the poster wrote `job` and `waiter` before publishing `posted` (Acquire
        // above) and does not touch them until `finished` is stored below.
        let (job, waiter) = unsafe { (*slot.job.get(), (*slot.waiter.get()).clone()) };
        if let Some((task, index)) = job {
            let _solo = Installed::new(Some(Team::solo()));
            // SAFETY: the task outlives this call: its poster waits for `finished`.
            let r = catch_unwind(AssertUnwindSafe(|| unsafe { (*task)(index) }));
            if r.is_err() {
                slot.panicked.store(true, Ordering::Relaxed);
            }
        }
        slot.finished.store(seen, Ordering::Release);
        if let Some(w) = waiter {
            w.unpark();
        }
    }
}

/// A contiguous range of a pool's workers plus the thread that leads it.
#[derive(Clone, Copy)]
struct Team {
    inner: *const Inner,
    first: usize,
    workers: usize,
}

// SAFETY: a team only points to a pool's `Inner` (which is `Sync`), and is only installed
// while the pool is borrowed by `install`, so the pointer stays valid wherever it is used.
unsafe impl Send for Team {}
// SAFETY: as above; a team is a read-only description.
unsafe impl Sync for Team {}

impl Team {
    /// A team of one (the current thread only).
    fn solo() -> Self {
        Self {
            inner: std::ptr::null(),
            first: 0,
            workers: 0,
        }
    }

    fn threads(self) -> usize {
        self.workers + 1
    }
}

thread_local! {
    static CURRENT: Cell<Option<Team>> = const { Cell::new(None) };
}

/// Sets the thread's team and restores the previous one when dropped (also on unwind).
struct Installed(Option<Team>);

impl Installed {
    fn new(team: Option<Team>) -> Self {
        Self(CURRENT.with(|c| c.replace(team)))
    }
}

impl Drop for Installed {
    fn drop(&mut self) {
        CURRENT.with(|c| c.set(self.0));
    }
}

/// Threads of the calling thread's team, or `None` outside [`ThreadPool::install`].
pub fn current_threads() -> Option<usize> {
    CURRENT.with(|c| c.get()).map(Team::threads)
}

/// Post `task(index)` to worker `w` of the team's pool; returns the generation to wait for.
///
/// # Safety
/// The worker must be idle and posted to by no other thread meanwhile (team discipline), and
/// `task` must stay alive until [`wait`] for this generation returns.
unsafe fn post<'a>(
    team: Team,
    w: usize,
    task: &'a (dyn Fn(usize) + Sync + 'a),
    index: usize,
    me: &Thread,
) -> usize {
    // SAFETY: team.inner points to a live pool (installed teams borrow it); w < its workers.
    unsafe {
        let inner = &*team.inner;
        let slot = &inner.slots[w];
        // Lifetime erased: the caller waits for `finished` before `task`'s borrow ends.
        let task = std::mem::transmute::<*const (dyn Fn(usize) + Sync + 'a), *const Task>(task);
        *slot.job.get() = Some((task, index));
        *slot.waiter.get() = Some(me.clone());
        let g = slot.posted.load(Ordering::Relaxed) + 1;
        slot.posted.store(g, Ordering::Release);
        if let Some(t) = inner.threads.get().and_then(|t| t.get(w)) {
            t.unpark();
        }
        g
    }
}

/// Wait until worker `w` finished generation `g`; returns whether its task panicked.
///
/// # Safety
/// `team.inner` points to a live pool with worker `w`.
unsafe fn wait(team: Team, w: usize, g: usize) -> bool {
    // SAFETY: see the contract.
    let slot = unsafe { &(*team.inner).slots[w] };
    let mut spins = 0;
    while slot.finished.load(Ordering::Acquire) != g {
        if spins < SPIN {
            spins += 1;
            std::hint::spin_loop();
        } else {
            thread::park();
        }
    }
    slot.panicked.swap(false, Ordering::Relaxed)
}

/// Waits for posted jobs when dropped, so a borrowed task outlives its workers' use even when
/// the caller's own part panics.
struct Pending<'a> {
    team: Team,
    jobs: &'a [(usize, usize)],
    panicked: bool,
}

impl Drop for Pending<'_> {
    fn drop(&mut self) {
        for &(w, g) in self.jobs {
            // SAFETY: the jobs were posted to this team's live pool.
            self.panicked |= unsafe { wait(self.team, w, g) };
        }
        if self.panicked && !thread::panicking() {
            panic!("an intra-op worker task panicked");
        }
    }
}

/// Most tasks one [`run`] hands out (the rest of `n` is clamped away).
pub const MAX_TASKS: usize = 64;

/// Run `f(0)`, ..., `f(n - 1)` on the calling thread's team: task 0 on the caller, task `i` on
/// the team's worker `i - 1` for `i` below the team's threads (and [`MAX_TASKS`]); tasks past
/// that run on the caller after task 0. Without a team every task runs on the caller, in order.
/// Returns when all have finished. Allocates nothing. Split work into
/// [`current_threads`] tasks.
pub fn run(n: usize, f: &(dyn Fn(usize) + Sync)) {
    let Some(team) = CURRENT.with(|c| c.get()) else {
        (0..n).for_each(f);
        return;
    };
    let n_par = n.min(team.threads()).min(MAX_TASKS);
    if n_par <= 1 {
        let _solo = Installed::new(Some(Team::solo()));
        (0..n).for_each(f);
        return;
    }
    let n_all = n;
    let n = n_par;
    let me = thread::current();
    let mut jobs = [(0usize, 0usize); MAX_TASKS];
    for (i, job) in jobs.iter_mut().enumerate().take(n).skip(1) {
        let w = team.first + i - 1;
        // SAFETY: workers first..first + workers belong to this team only, and are idle (every
        // earlier run waited for them); `Pending` waits before `f`'s borrow ends.
        *job = (w, unsafe { post(team, w, f, i, &me) });
    }
    let _pending = Pending {
        team,
        jobs: &jobs[1..n],
        panicked: false,
    };
    let _solo = Installed::new(Some(Team::solo()));
    f(0);
    (n..n_all).for_each(f);
}

/// Run `a` and `b` concurrently on two halves of the calling thread's team (`a` on the caller
/// with `threads / 2` threads, `b` on a worker leading the rest); each half is the team of
/// nested calls. With a team of one, or none, runs `a` then `b` on the caller.
pub fn join<RA, RB>(a: impl FnOnce() -> RA + Send, b: impl FnOnce() -> RB + Send) -> (RA, RB)
where
    RA: Send,
    RB: Send,
{
    let team = match CURRENT.with(|c| c.get()) {
        Some(t) if t.threads() >= 2 => t,
        _ => {
            let ra = a();
            return (ra, b());
        }
    };
    let a_threads = team.threads() / 2;
    let team_a = Team {
        workers: a_threads - 1,
        ..team
    };
    let leader = team.first + a_threads - 1;
    let team_b = Team {
        inner: team.inner,
        first: leader + 1,
        workers: team.threads() - a_threads - 1,
    };
    let b = Mutex::new(Some(b));
    let rb = Mutex::new(None);
    let task = |_: usize| {
        let _team = Installed::new(Some(team_b));
        let f = b.lock().unwrap_or_else(|p| p.into_inner()).take();
        if let Some(f) = f {
            let r = f();
            *rb.lock().unwrap_or_else(|p| p.into_inner()) = Some(r);
        }
    };
    let me = thread::current();
    // SAFETY: the leader belongs to this team and is idle; `Pending` waits before `task`'s
    // borrow ends.
    let job = [(leader, unsafe { post(team, leader, &task, 1, &me) })];
    let ra = {
        let _pending = Pending {
            team,
            jobs: &job,
            panicked: false,
        };
        let _team = Installed::new(Some(team_a));
        a()
    };
    let rb = rb.into_inner().unwrap_or_else(|p| p.into_inner());
    match rb {
        Some(rb) => (ra, rb),
        // Unreachable: a panicking `b` makes `Pending` panic above.
        None => panic!("intra-op join: the second task produced no result"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicU64;

    #[test]
    fn run_covers_every_task_once() {
        for threads in 1..=4 {
            let pool = ThreadPool::new(threads).unwrap();
            assert_eq!(pool.threads(), threads);
            for n in 0..8 {
                let hits: Vec<AtomicU64> = (0..8).map(|_| AtomicU64::new(0)).collect();
                pool.install(|| {
                    for _ in 0..50 {
                        run(n, &|i| {
                            hits[i].fetch_add(1, Ordering::Relaxed);
                        });
                    }
                });
                for (i, h) in hits.iter().enumerate() {
                    let want = if i < n { 50 } else { 0 };
                    assert_eq!(
                        h.load(Ordering::Relaxed),
                        want,
                        "threads {threads} n {n} i {i}"
                    );
                }
            }
        }
    }

    #[test]
    fn every_thread_of_a_team_flushes_subnormals_and_the_caller_is_restored() {
        if !crate::util::fpu::flush_enabled() {
            eprintln!("skipped: MOSTS_DENORMALS=ieee in the environment");
            return;
        }
        use crate::util::fpu::FlushDenormals;
        let before = FlushDenormals::active();
        let pool = ThreadPool::new(3).unwrap();
        let seen: Vec<AtomicBool> = (0..3).map(|_| AtomicBool::new(false)).collect();
        pool.install(|| {
            run(3, &|i| {
                seen[i].store(FlushDenormals::active(), Ordering::Relaxed)
            });
        });
        assert!(seen.iter().all(|s| s.load(Ordering::Relaxed)));
        assert_eq!(FlushDenormals::active(), before);
    }

    #[test]
    fn no_team_runs_inline_in_order() {
        assert_eq!(current_threads(), None);
        let order = Mutex::new(Vec::new());
        run(3, &|i| order.lock().unwrap().push(i));
        assert_eq!(*order.lock().unwrap(), vec![0, 1, 2]);
    }

    #[test]
    fn join_splits_the_team_and_nests() {
        for threads in 1..=5 {
            let pool = ThreadPool::new(threads).unwrap();
            let (a, b) = pool.install(|| {
                join(
                    || {
                        let t = current_threads();
                        let sum = AtomicU64::new(0);
                        run(8, &|i| {
                            sum.fetch_add(i as u64 + 1, Ordering::Relaxed);
                        });
                        (t, sum.load(Ordering::Relaxed))
                    },
                    || {
                        let t = current_threads();
                        let sum = AtomicU64::new(0);
                        run(8, &|i| {
                            sum.fetch_add(i as u64 + 1, Ordering::Relaxed);
                        });
                        (t, sum.load(Ordering::Relaxed))
                    },
                )
            });
            let (ta, tb) = if threads >= 2 {
                (threads / 2, threads - threads / 2)
            } else {
                (1, 1)
            };
            assert_eq!(a.0, Some(ta), "threads {threads}");
            assert_eq!(b.0, Some(tb), "threads {threads}");
            assert_eq!(a.1, 36);
            assert_eq!(b.1, 36);
        }
    }

    #[test]
    fn nested_run_inside_a_task_is_inline() {
        let pool = ThreadPool::new(3).unwrap();
        let inner_threads = Mutex::new(Vec::new());
        pool.install(|| {
            run(3, &|_| {
                inner_threads.lock().unwrap().push(current_threads());
                let inner = AtomicU64::new(0);
                run(3, &|_| {
                    inner.fetch_add(1, Ordering::Relaxed);
                });
                assert_eq!(inner.load(Ordering::Relaxed), 3);
            })
        });
        assert_eq!(*inner_threads.lock().unwrap(), vec![Some(1); 3]);
    }

    #[test]
    fn a_panicking_task_panics_the_caller_after_all_finished() {
        let pool = ThreadPool::new(2).unwrap();
        let done = AtomicU64::new(0);
        let r = catch_unwind(AssertUnwindSafe(|| {
            pool.install(|| {
                run(2, &|i| {
                    if i == 1 {
                        panic!("task 1");
                    }
                    done.fetch_add(1, Ordering::Relaxed);
                })
            })
        }));
        assert!(r.is_err());
        assert_eq!(done.load(Ordering::Relaxed), 1);
        // The pool still works.
        let n = AtomicU64::new(0);
        pool.install(|| {
            run(2, &|_| {
                n.fetch_add(1, Ordering::Relaxed);
            })
        });
        assert_eq!(n.load(Ordering::Relaxed), 2);
    }
}
