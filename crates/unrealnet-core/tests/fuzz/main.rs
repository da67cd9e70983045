//! Stable-toolchain fuzzing of every decoder of untrusted bytes: a seeded
//! mutator ([`mutator`]) over the fixtures (`tests/fixtures/`,
//! `tests/fixtures/ros/`) and the fuzz corpus (`tests/fuzz_corpus/`), each
//! case run under `catch_unwind` and checked by [`harness::run`]: no panic,
//! Ok or Err, and no more points than the input can hold.
//!
//! `UNREALNET_FUZZ_CASES` (cases per decoder, default 1000) and
//! `UNREALNET_FUZZ_SEED` (default 1) make longer or other runs;
//! `scripts/fuzz.sh` runs them under a memory cap. A failure names the
//! decoder, seed and case, and leaves the input in
//! `target/fuzz-failures/`.
//!
//! The ignored tests are tools: `laz_hunt` searches mutations of
//! `cloud.laz` for ones that abort or panic the old (unwrapped) LAZ path,
//! each in a child process under `prlimit --as`, and `laz_child` is what
//! that child runs.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod harness;
mod mutator;

use harness::Target;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::time::Instant;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn files(dir: &Path, pred: impl Fn(&str) -> bool) -> Vec<PathBuf> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_file())
                .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(&pred))
                .collect()
        })
        .unwrap_or_default();
    out.sort();
    out
}

/// The seed inputs of a target, as bytes.
fn corpus(target: Target) -> Vec<(String, Vec<u8>)> {
    let fx = repo().join("tests/fixtures");
    let ros = fx.join("ros");
    let fc = repo().join("tests/fuzz_corpus").join(target.name());
    let mut paths = match target {
        Target::Pcd => files(&fx, |n| n.ends_with(".pcd")),
        Target::Ply => files(&fx, |n| n.ends_with(".ply")),
        Target::Las => files(&fx, |n| n.ends_with(".las") || n.ends_with(".laz")),
        Target::E57 => files(&fx, |n| n.ends_with(".e57")),
        Target::Kitti => files(&fx, |n| n.ends_with(".kitti.bin")),
        Target::Sidecar => {
            let json = std::fs::read(fx.join("cloud_sidecar.json")).unwrap();
            let bin = std::fs::read(fx.join("cloud_sidecar.bin")).unwrap();
            let mut out = vec![(
                "cloud_sidecar".to_string(),
                harness::pack_sidecar(&json, &bin),
            )];
            for p in files(&fc, |_| true) {
                out.push((p.display().to_string(), std::fs::read(&p).unwrap()));
            }
            return out;
        }
        Target::PointCloud2 => files(&ros, |n| {
            n.ends_with(".cdr") && !n.starts_with("odometry") && !n.starts_with("pose")
        }),
        Target::Odometry => files(&ros, |n| n.starts_with("odometry") || n.starts_with("bad_")),
        Target::PoseStamped => files(&ros, |n| n.starts_with("pose") || n.starts_with("odometry")),
        Target::PoseWithCovarianceStamped => files(&ros, |n| {
            n.starts_with("pose_with_covariance") || n.starts_with("odometry")
        }),
        Target::TfMessage => files(&fx.join("ros_out"), |n| n.starts_with("tf_message")),
    };
    paths.extend(files(&fc, |_| true));
    assert!(!paths.is_empty(), "no corpus for {}", target.name());
    paths
        .into_iter()
        .map(|p| (p.display().to_string(), std::fs::read(&p).unwrap()))
        .collect()
}

fn save_failure(target: Target, seed: u64, case: u64, data: &[u8]) -> PathBuf {
    let dir = repo().join("target/fuzz-failures");
    let _ = std::fs::create_dir_all(&dir);
    let path = dir.join(format!("{}-seed{seed}-case{case}.bin", target.name()));
    let _ = std::fs::write(&path, data);
    path
}

/// Runs one input: whether the decoder said Ok, or on a panic or a bound
/// violation, the failure message.
fn check(target: Target, data: &[u8], dir: &Path) -> Result<bool, String> {
    match catch_unwind(AssertUnwindSafe(|| harness::run(target, data, dir))) {
        Ok(Ok(outcome)) => Ok(outcome.is_ok()),
        Ok(Err(bug)) => Err(bug),
        Err(panic) => Err(format!(
            "panicked: {}",
            panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| (*s).to_string()))
                .unwrap_or_default()
        )),
    }
}

/// The fuzz loop of one target: the corpus as is, then `cases` mutations.
fn fuzz(target: Target) {
    let cases = env_u64("UNREALNET_FUZZ_CASES", 1000);
    let seed = env_u64("UNREALNET_FUZZ_SEED", 1);
    let corpus = corpus(target);
    let dir = harness::scratch_dir(target.name());
    let started = Instant::now();
    let mut failures = Vec::new();
    let (mut ok, mut err) = (0u64, 0u64);
    for (name, data) in &corpus {
        if let Err(f) = check(target, data, &dir) {
            failures.push(format!("{}: corpus file {name}: {f}", target.name()));
        }
    }
    for case in 0..cases {
        let (_, base) = &corpus[(case as usize) % corpus.len()];
        let (_, other) = &corpus[(case as usize * 7 + 3) % corpus.len()];
        let data = mutator::mutate(base, other, seed, case);
        match check(target, &data, &dir) {
            Ok(true) => ok += 1,
            Ok(false) => err += 1,
            Err(f) => {
                let saved = save_failure(target, seed, case, &data);
                failures.push(format!(
                    "{}: seed {seed} case {case} ({} bytes, saved to {}): {f}",
                    target.name(),
                    data.len(),
                    saved.display()
                ));
                if failures.len() >= 10 {
                    break;
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    eprintln!(
        "fuzz {}: {cases} cases over {} corpus files, seed {seed}: {ok} Ok, {err} Err, {} failures, {:.1} s",
        target.name(),
        corpus.len(),
        failures.len(),
        started.elapsed().as_secs_f64()
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn fuzz_pcd() {
    fuzz(Target::Pcd);
}

#[test]
fn fuzz_ply() {
    fuzz(Target::Ply);
}

#[test]
fn fuzz_las_laz() {
    fuzz(Target::Las);
}

#[test]
fn fuzz_e57() {
    fuzz(Target::E57);
}

#[test]
fn fuzz_kitti() {
    fuzz(Target::Kitti);
}

#[test]
fn fuzz_sidecar() {
    fuzz(Target::Sidecar);
}

#[test]
fn fuzz_pointcloud2() {
    fuzz(Target::PointCloud2);
}

#[test]
fn fuzz_odometry() {
    fuzz(Target::Odometry);
}

#[test]
fn fuzz_pose_stamped() {
    fuzz(Target::PoseStamped);
}

#[test]
fn fuzz_pose_with_covariance_stamped() {
    fuzz(Target::PoseWithCovarianceStamped);
}

#[test]
fn fuzz_tf_message() {
    fuzz(Target::TfMessage);
}

/// Every file of `tests/fuzz_corpus/las/` made the LAZ path of the `las`
/// dependency abort (an allocation of gigabytes from a 1.5 KB file) or
/// panic before the reader's checks; each is now a clean format error.
#[test]
fn laz_fuzz_corpus_is_a_clean_error() {
    let dir = repo().join("tests/fuzz_corpus/las");
    let corpus = files(&dir, |n| n.ends_with(".laz"));
    assert!(
        corpus.len() >= 3,
        "the LAZ corpus is missing: {}",
        dir.display()
    );
    for path in corpus {
        let started = Instant::now();
        let res = catch_unwind(|| unrealnet_core::io::las::read(&path));
        let res = res.unwrap_or_else(|_| panic!("{} panicked", path.display()));
        let err = match res {
            Ok(c) => panic!("{} read as {} points", path.display(), c.xyz().len()),
            Err(e) => e,
        };
        assert!(
            matches!(err, unrealnet_core::Error::Format { .. }),
            "{}: {err:?}",
            path.display()
        );
        assert!(
            started.elapsed().as_secs_f64() < 2.0,
            "{} took {:?}",
            path.display(),
            started.elapsed()
        );
    }
}

/// The other half of the regression: each corpus file did break the old,
/// unwrapped path (straight into the `las` crate): run in a child process
/// under `prlimit --as=1000000000`, it aborts on an allocation or panics.
/// Skipped where `prlimit` is missing.
#[test]
fn laz_fuzz_corpus_broke_the_old_path() {
    if !Path::new("/usr/bin/prlimit").exists() {
        eprintln!("skipped: no /usr/bin/prlimit");
        return;
    }
    let exe = std::env::current_exe().unwrap();
    let dir = repo().join("tests/fuzz_corpus/las");
    for path in files(&dir, |n| n.ends_with(".laz")) {
        let child = std::process::Command::new("/usr/bin/prlimit")
            .args(["--as=1000000000", "--"])
            .arg(&exe)
            .args([
                "--ignored",
                "--exact",
                "laz_child",
                "--nocapture",
                "--test-threads=1",
            ])
            .env("UNREALNET_FUZZ_FILE", &path)
            .env("UNREALNET_FUZZ_OLD", "1")
            .env("RUST_BACKTRACE", "0")
            .output()
            .unwrap();
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&child.stdout),
            String::from_utf8_lossy(&child.stderr)
        );
        let aborted = {
            use std::os::unix::process::ExitStatusExt;
            child.status.signal() == Some(6)
        };
        assert!(
            !child.status.success()
                && (aborted
                    || text.contains("memory allocation of")
                    || text.contains("panicked at")),
            "{} did not abort or panic the old path ({:?}): {text}",
            path.display(),
            child.status
        );
    }
}

/// The LAZ read as it was before the wrap: straight into the `las` crate
/// (header, VLRs, chunk table, batches of 2^20 points), no checks.
fn old_laz_read(path: &Path) -> Result<usize, String> {
    let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let mut reader =
        ::las::Reader::new(std::io::BufReader::new(file)).map_err(|e| e.to_string())?;
    let total = reader.header().number_of_points();
    let mut batch = ::las::PointDataBuilder::new()
        .for_header(reader.header())
        .build();
    let mut done = 0u64;
    while done < total {
        let want = (total - done).min(1 << 20);
        let got = reader
            .fill_points(want, &mut batch)
            .map_err(|e| e.to_string())?;
        if got < want {
            return Err("short".into());
        }
        done += got;
    }
    Ok(done as usize)
}

/// Child of `laz_hunt`: reads `UNREALNET_FUZZ_FILE` with the old path
/// (`UNREALNET_FUZZ_OLD=1`) or the reader, and prints the outcome.
#[test]
#[ignore = "a tool: run by laz_hunt in a child process under a memory cap"]
fn laz_child() {
    let Ok(path) = std::env::var("UNREALNET_FUZZ_FILE") else {
        return;
    };
    let path = PathBuf::from(path);
    if std::env::var("UNREALNET_FUZZ_OLD").is_ok_and(|v| v == "1") {
        println!("OUTCOME {:?}", old_laz_read(&path));
    } else {
        println!(
            "OUTCOME {:?}",
            unrealnet_core::io::las::read(&path).map(|c| c.xyz().len())
        );
    }
}

/// Searches for LAZ files that abort or panic a reader: field overwrites of
/// `cloud.laz`'s LAZ VLR, chunk-table offset, chunk table and first chunk's
/// layer sizes, plus mutator cases, each read in a child process (this test
/// binary's `laz_child`) under `prlimit --as=2000000000`. Writes each file
/// that aborted, panicked or peaked over 200 MB to `UNREALNET_FUZZ_HUNT_OUT`
/// and prints a table.
#[test]
#[ignore = "a tool: spawns hundreds of capped child processes"]
fn laz_hunt() {
    let out = PathBuf::from(
        std::env::var("UNREALNET_FUZZ_HUNT_OUT").unwrap_or_else(|_| "/tmp/laz_hunt".into()),
    );
    std::fs::create_dir_all(&out).unwrap();
    let old = std::env::var("UNREALNET_FUZZ_OLD").unwrap_or_else(|_| "1".into());
    let base = std::fs::read(repo().join("tests/fixtures/cloud.laz")).unwrap();
    let exe = std::env::current_exe().unwrap();
    let mut inputs: Vec<(String, Vec<u8>)> = Vec::new();
    let len = base.len();
    // offsets: the LAZ VLR's data (375 + 54 .. 469), the chunk-table offset
    // (469..477), the first chunk's raw point, count and layer sizes
    // (477..547), the chunk table at the end (last 24 bytes)
    let mut offsets: Vec<usize> = (429..469).step_by(2).collect();
    offsets.extend(469..477);
    offsets.extend((507..547).step_by(4));
    offsets.extend((len - 24..len).step_by(2));
    for &at in &offsets {
        for (w, v) in [
            (4usize, 0xffff_ffffu64),
            (4, 0x7fff_ffff),
            (4, 0xe586_9a77),
            (2, 0xffff),
            (4, 0),
            (8, 0x7fff_ffff_ffff_ffff),
        ] {
            if at + w > len {
                continue;
            }
            let mut d = base.clone();
            d[at..at + w].copy_from_slice(&v.to_le_bytes()[..w]);
            inputs.push((format!("set{w}_{at}_{v:x}"), d));
        }
    }
    let cases = env_u64("UNREALNET_FUZZ_CASES", 1000);
    for case in 0..cases {
        inputs.push((
            format!("mut_{case}"),
            mutator::mutate(&base, &base, 7, case),
        ));
    }
    let scratch = harness::scratch_dir("hunt");
    let (mut aborts, mut panics, mut big) = (0, 0, 0);
    for (name, data) in &inputs {
        let file = scratch.join("case.laz");
        std::fs::write(&file, data).unwrap();
        let started = Instant::now();
        let child = std::process::Command::new("/usr/bin/time")
            .args(["-f", "MAXRSS_KB %M", "prlimit", "--as=2000000000", "--"])
            .arg(&exe)
            .args([
                "--ignored",
                "--exact",
                "laz_child",
                "--nocapture",
                "--test-threads=1",
            ])
            .env("UNREALNET_FUZZ_FILE", &file)
            .env("UNREALNET_FUZZ_OLD", &old)
            .output()
            .unwrap();
        let secs = started.elapsed().as_secs_f64();
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&child.stdout),
            String::from_utf8_lossy(&child.stderr)
        );
        let rss_kb: u64 = text
            .lines()
            .find_map(|l| l.strip_prefix("MAXRSS_KB "))
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or(0);
        let kind = if text.contains("memory allocation of") {
            aborts += 1;
            "ABORT"
        } else if text.contains("panicked at") {
            panics += 1;
            "PANIC"
        } else if rss_kb > 200_000 {
            big += 1;
            "BIG"
        } else {
            continue;
        };
        let detail: String = text
            .lines()
            .filter(|l| {
                l.contains("memory allocation")
                    || l.contains("panicked at")
                    || l.contains("OUTCOME")
            })
            .collect::<Vec<_>>()
            .join(" | ");
        println!("{kind} {name} rss={rss_kb}KB {secs:.2}s {detail}");
        std::fs::write(out.join(format!("{kind}-{name}.laz")), data).unwrap();
    }
    println!(
        "hunt: {} inputs, old={old}: {aborts} aborts, {panics} panics, {big} over 200 MB",
        inputs.len()
    );
}
