//! Running a computation split in parts on several threads.
//!
//! The hot passes that split their work (pillarisation, the PointNet pool)
//! hand parts to rayon's global pool rather than spawning OS threads: on
//! the 2-core VM a scoped thread spawned after idle takes about 100 µs to
//! start and join, as much as the half of a pass it would take over, while
//! a parked pool worker is running again in a fraction of that. The pool
//! is created on first use with one worker per CPU; a part waits for a
//! free worker when all are busy (the results are the same either way: a
//! part's output depends on its input only).

/// Points from which a pass is split over threads, when it is given more
/// than one (below, handing a part over costs more than it saves): the
/// pillarisation ([`crate::pillar::PillarSpec::pillarize_on`], of the input
/// and then of the kept points) and the PointNet pool
/// ([`crate::pointnet::PointNet::pool_reusing_on`], of the kept points).
pub const PARALLEL_MIN_POINTS: usize = 16_384;

/// Runs `jobs` and returns their results in order. With `spread`, the first
/// job runs on the calling thread and the others on rayon's pool at the same
/// time; without, all run one after another on the calling thread.
/// A panic in a job is re-raised here.
pub fn run<R: Send, F: FnOnce() -> R + Send>(
    jobs: impl Iterator<Item = F>,
    spread: bool,
) -> Vec<R> {
    if !spread {
        return jobs.map(|job| job()).collect();
    }
    let jobs: Vec<F> = jobs.collect();
    let mut results: Vec<Option<R>> = jobs.iter().map(|_| None).collect();
    rayon::in_place_scope(|scope| {
        let mut parts = jobs.into_iter().zip(results.iter_mut());
        let mine = parts.next();
        for (job, slot) in parts {
            scope.spawn(move |_| *slot = Some(job()));
        }
        if let Some((job, slot)) = mine {
            *slot = Some(job());
        }
    });
    // the scope returned, so every job ran and filled its slot
    results.into_iter().flatten().collect()
}

#[cfg(test)]
mod tests {
    use super::run;

    #[test]
    fn results_in_job_order_spread_or_not() {
        for spread in [false, true] {
            let jobs = (0..9u64).map(|k| move || (k, std::thread::current().id()));
            let out = run(jobs, spread);
            assert_eq!(
                out.iter().map(|r| r.0).collect::<Vec<_>>(),
                (0..9).collect::<Vec<_>>()
            );
            // the first job always runs on the caller
            assert_eq!(out[0].1, std::thread::current().id());
            let elsewhere = out
                .iter()
                .filter(|r| r.1 != std::thread::current().id())
                .count();
            assert_eq!(
                elsewhere > 0,
                spread,
                "{elsewhere} jobs off the calling thread"
            );
        }
    }

    #[test]
    #[should_panic(expected = "part 3 failed")]
    fn a_panicking_part_panics_the_caller() {
        let jobs = (0..4).map(|k| move || assert!(k != 3, "part {k} failed"));
        run(jobs, true);
    }
}
