//! Splitting the grid's rows over threads.

/// Runs `work` on every job, each on its own scoped thread (the first on the
/// caller's), and returns the results in job order when all are done.
pub(super) fn run_jobs<T: Send, R: Send>(jobs: Vec<T>, work: impl Fn(T) -> R + Sync) -> Vec<R> {
    let mut jobs = jobs.into_iter();
    let Some(first) = jobs.next() else {
        return Vec::new();
    };
    if jobs.len() == 0 {
        return vec![work(first)];
    }
    std::thread::scope(|s| {
        let work = &work;
        let others: Vec<_> = jobs.map(|job| s.spawn(move || work(job))).collect();
        let mut out = vec![work(first)];
        for handle in others {
            // a panic in a job is a bug: carry it to the caller
            out.push(
                handle
                    .join()
                    .unwrap_or_else(|e| std::panic::resume_unwind(e)),
            );
        }
        out
    })
}

/// `0..len` cut into `parts` contiguous ranges of nearly equal length.
pub(super) fn split_even(len: usize, parts: usize) -> Vec<std::ops::Range<usize>> {
    let parts = parts.clamp(1, len.max(1));
    (0..parts)
        .map(|i| i * len / parts..(i + 1) * len / parts)
        .collect()
}
