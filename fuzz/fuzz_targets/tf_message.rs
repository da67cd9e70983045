//! libFuzzer target: `tf_message` (see crates/unrealnet-core/tests/fuzz/harness.rs).
#![no_main]

#[path = "../../crates/unrealnet-core/tests/fuzz/harness.rs"]
mod harness;

use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

static DIR: OnceLock<std::path::PathBuf> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    let dir = DIR.get_or_init(|| harness::scratch_dir("libfuzzer-tf_message"));
    // Ok or Err from the decoder are both fine; a bound violation is a bug
    if let Err(bug) = harness::run(harness::Target::TfMessage, data, dir) {
        panic!("{bug}");
    }
});
