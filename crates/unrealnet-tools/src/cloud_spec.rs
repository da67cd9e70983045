//! The `--cloud` value of `unrealnet bench` and `unrealnet loadtest`: a
//! cloud file, `PATH@F` (scaled by F) or `sim[:SEED]` (a simulated legged
//! robot's OS1-128 scan).

use unrealnet_core::error::{Error, Result};
use unrealnet_core::io::CloudFormat;
use unrealnet_service::cloud::read_points;
use unrealnet_service::config::resolve_data_path;

/// The points of a `--cloud` value: a cloud file, `PATH@F` (scaled by F)
/// or `sim[:SEED]` (see `unrealnet bench --cloud`); in `G`, m.
pub fn read_bench_cloud(spec: &str, format: Option<CloudFormat>) -> Result<Vec<[f32; 3]>> {
    Ok(if spec == "sim" || spec.starts_with("sim:") {
        let seed = match spec.strip_prefix("sim:") {
            Some(s) => s.parse::<u64>().map_err(|_| {
                Error::invalid(
                    "--cloud",
                    format!("`{spec}`: sim:SEED needs an integer seed"),
                )
            })?,
            None => 5,
        };
        let mut walker = unrealnet_sim::walker::Walker::with_lidar(seed, "os1-128", 1024)?;
        walker.step().1
    } else {
        let (path, scale) = match spec.rsplit_once('@') {
            Some((p, f)) => {
                let f: f32 = f.parse().map_err(|_| {
                    Error::invalid("--cloud", format!("`{spec}`: PATH@F needs a number F"))
                })?;
                if !(f.is_finite() && f > 0.0) {
                    return Err(Error::invalid(
                        "--cloud",
                        format!("`{spec}`: the scale must be > 0"),
                    ));
                }
                (p, f)
            }
            None => (spec, 1.0),
        };
        let path = resolve_data_path(std::path::Path::new(path)).unwrap_or_else(|| path.into());
        let (mut points, _) = read_points(&path, format, false)?;
        if scale != 1.0 {
            points.iter_mut().for_each(|p| *p = p.map(|v| v * scale));
        }
        points
    })
}
