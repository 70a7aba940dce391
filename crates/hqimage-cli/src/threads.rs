//! Where the process's numeric work runs: on the main thread, as one of rayon's
//! workers.
//!
//! The libraries parallelise their inner loops with rayon (rows of a warp, filters of
//! a bank, the two images of a pair). Called from a thread outside rayon's pool, every
//! such loop is handed to the pool as a job and the caller sleeps until it is done: two
//! context switches per loop, and a registration runs hundreds of loops. With the main
//! thread made worker 0 of the global pool, a loop runs in place and only the share
//! the other workers steal leaves the thread. On the 42 `noise` pairs of one-shot
//! `hqimage register --method phase` (scratch loop, 2 cores) this took the kernel's
//! share of the run time from 0.90 to 0.59 s and the wall time by about 12 %, every
//! matrix unchanged.

/// Makes the calling thread (the main thread, before any parallel work) worker 0 of
/// rayon's global pool, with one worker per core (rayon's default count,
/// `RAYON_NUM_THREADS` honoured). If the pool already exists, nothing changes and the
/// work only runs as before.
pub fn work_on_main_thread() {
    // the only error is a pool that was already built: then the loops still run there
    let _ = rayon::ThreadPoolBuilder::new()
        .use_current_thread()
        .build_global();
}
