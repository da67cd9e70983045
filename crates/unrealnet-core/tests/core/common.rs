//! Helpers shared by the integration tests of the core, the simulation and
//! the service (included by path from `unrealnet-sim` and the top crate): deterministic synthetic clouds
//! and paths to the real data.
// each including test crate uses a part of it
#![allow(dead_code)]

use unrealnet_core::cloud::PointCloud;

/// The workspace root (the folder of `Cargo.lock`) of whichever crate's
/// tests include this file.
pub fn workspace() -> std::path::PathBuf {
    let here = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    here.ancestors()
        .find(|p| p.join("Cargo.lock").is_file())
        .unwrap_or(here)
        .to_path_buf()
}

/// Path of a file in the shared real-data folder (beside the repository).
pub fn real_data(rel: &str) -> std::path::PathBuf {
    workspace().join("../shared/data/real").join(rel)
}

/// A small deterministic PRNG (SplitMix64) so tests need no extra crates.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Standard normal by Box-Muller.
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// Points on a regular lattice of `spacing_m` over `[-half, half]²`, with
/// height given by `z(x, y)`.
pub fn lattice(half_m: f64, spacing_m: f64, z: impl Fn(f64, f64) -> f64) -> PointCloud {
    let steps = (2.0 * half_m / spacing_m).round() as i64;
    let mut xyz = Vec::new();
    for i in 0..=steps {
        for j in 0..=steps {
            let x = -half_m + i as f64 * spacing_m;
            let y = -half_m + j as f64 * spacing_m;
            xyz.push([x as f32, y as f32, z(x, y) as f32]);
        }
    }
    PointCloud::from_xyz(xyz)
}

/// Median of the finite values.
pub fn median(values: impl IntoIterator<Item = f32>) -> f32 {
    let mut v: Vec<f32> = values.into_iter().filter(|x| x.is_finite()).collect();
    assert!(!v.is_empty(), "median of nothing");
    v.sort_unstable_by(f32::total_cmp);
    v[v.len() / 2]
}
