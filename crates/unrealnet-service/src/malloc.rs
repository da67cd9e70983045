//! glibc's allocator arenas, which the deploy files bound.
//!
//! glibc gives every thread that allocates under contention an arena of its
//! own (up to 8 per core). The service's threads (tokio workers, ONNX
//! Runtime's, Zenoh's, blocking I/O) churn the same buffers: clouds,
//! predictions and 81 KiB world tiles written out and read back as a robot
//! walks. Freed blocks stay in the arena that allocated them, so the
//! resident size grows with the arenas until each holds its own copy of the
//! working set: in the walk soak (docs/reliability.md, "A 1 km walk") RSS
//! rose from 249 to 365 MiB in 160 s with the default and stayed within
//! 226-257 MiB with `MALLOC_ARENA_MAX=2`, at the same throughput. glibc
//! reads the variable when the process starts, so it is set where the
//! process is started: the Dockerfile, the systemd unit, compose and the
//! Kubernetes Deployments (`deploy/validate.py` checks each).

/// The arenas the deploy files set (`MALLOC_ARENA_MAX`).
pub const RECOMMENDED_ARENAS: u32 = 2;

/// A warning for the start-up log when the process runs on glibc without
/// `MALLOC_ARENA_MAX` (`None`: set, or not glibc).
pub fn arena_warning() -> Option<String> {
    if !cfg!(all(target_os = "linux", target_env = "gnu")) {
        return None;
    }
    match std::env::var("MALLOC_ARENA_MAX") {
        Ok(v) if v.trim().parse::<u32>().is_ok_and(|n| n >= 1) => None,
        Ok(v) => Some(format!(
            "MALLOC_ARENA_MAX=`{v}` is not a positive number: glibc keeps its default arenas \
             (set it to {RECOMMENDED_ARENAS}; docs/reliability.md, \"A 1 km walk\")"
        )),
        Err(_) => Some(format!(
            "MALLOC_ARENA_MAX is not set: glibc's per-thread arenas let the resident size of a \
             walking fleet grow by about 40 % (set MALLOC_ARENA_MAX={RECOMMENDED_ARENAS} where the \
             service starts; the deploy files do; docs/reliability.md, \"A 1 km walk\")"
        )),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_warning_names_the_variable_and_the_value_to_set() {
        // the test process may or may not have it set; the text is what matters
        if let Some(w) = super::arena_warning() {
            assert!(w.contains("MALLOC_ARENA_MAX") && w.contains('2'), "{w}");
        }
    }
}
