//! libFuzzer target: `pose_with_covariance_stamped` (see crates/unrealnet-core/tests/fuzz/harness.rs).
#![no_main]

#[path = "../../crates/unrealnet-core/tests/fuzz/harness.rs"]
mod harness;

use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

static DIR: OnceLock<std::path::PathBuf> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    let dir = DIR.get_or_init(|| harness::scratch_dir("libfuzzer-pose_with_covariance_stamped"));
    // Ok or Err from the decoder are both fine; a bound violation is a bug
    if let Err(bug) = harness::run(harness::Target::PoseWithCovarianceStamped, data, dir) {
        panic!("{bug}");
    }
});
