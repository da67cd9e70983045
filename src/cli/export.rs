//! `unrealnet query map-export`: a robot's map as files a ROS / GIS user
//! opens directly (docs/export.md):
//!
//! * `R.yaml` + `R.pgm`: a Nav2 `map_server` map (trinary, 8-bit binary
//!   PGM, first row the largest y), from the service's OccupancyGrid cost
//!   map of the region (`ros_layout`) for the profile and risk: occupied
//!   (0) where the service decided lethal (100), unknown (205) where it
//!   said unknown (-1: the region's cells that never had points), free
//!   (254) everywhere else (graded and inscribed cells are traversable at
//!   the risk; Nav2's inflation layer inflates the obstacles again).
//! * `R_features.tif`: the features as a float32 GeoTIFF, one page per
//!   layer (the 7 means, then the 7 stddevs, in the service's feature
//!   order), NaN unknown, north-up like the PGM (first row the largest y,
//!   x along a row), each page with its ModelPixelScale / ModelTiepoint
//!   (the map frame's metres, no CRS) and GDAL_NODATA; `R_features.json`
//!   says the same (pages, units, geotransform).
//!
//! The cells are those of `GetRegion` over the box (`--region`), else over
//! the robot's current window (its fused map's grid), at `--cell-m`.

use super::numbers;
use clap::Args;
use serde_json::json;
use std::path::{Path, PathBuf};
use unrealnet_client::{Client, Source, pb, traversability_request};

/// Arguments of `unrealnet query map-export`.
#[derive(Debug, Args)]
pub struct MapExportArgs {
    /// Robot id (also the files' stem; characters other than letters,
    /// digits, `.`, `-` and `_` become `_`).
    #[arg(long)]
    pub robot: String,
    /// Preset profile of the cost map.
    #[arg(long, default_value = "spot")]
    pub profile: String,
    /// Risk tolerance in (0, 1].
    #[arg(long, default_value_t = 0.1)]
    pub risk: f64,
    /// Folder to write the files into (created).
    #[arg(long)]
    pub out: PathBuf,
    /// World box `x_min,y_min,x_max,y_max` (m, map frame); default: the
    /// robot's current window.
    #[arg(long, allow_hyphen_values = true)]
    pub region: Option<String>,
    /// Cell edge (m): the map's cell size (default) or a whole multiple.
    #[arg(long, allow_hyphen_values = true)]
    pub cell_m: Option<f64>,
}

/// The map_server thresholds written: 254 reads as free (occupancy 0.004),
/// 0 as occupied (1.0) and 205 as unknown (0.196..., between the two; with
/// Nav2's map_saver default free_thresh of 0.25 map_server would read the
/// 205 that map_saver writes for unknown as free).
const OCCUPIED_THRESH: f64 = 0.65;
const FREE_THRESH: f64 = 0.196;
/// Trinary pixel values.
const PGM_FREE: u8 = 254;
const PGM_OCCUPIED: u8 = 0;
const PGM_UNKNOWN: u8 = 205;

/// The trinary pixel of an OccupancyGrid value: the service's own decision.
fn trinary(v: i8) -> u8 {
    match v {
        100 => PGM_OCCUPIED,
        v if v < 0 => PGM_UNKNOWN,
        _ => PGM_FREE,
    }
}

/// A file stem from a robot id.
fn stem(robot: &str) -> String {
    let s: String = robot
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "._-".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() || s.chars().all(|c| c == '.') {
        "map".into()
    } else {
        s
    }
}

/// A float as YAML writes it (always with a `.` or an exponent).
fn yaml_f64(v: f64) -> String {
    let s = format!("{v}");
    if s.contains(['.', 'e', 'E']) {
        s
    } else {
        format!("{s}.0")
    }
}

/// A binary (P5) 8-bit PGM of an OccupancyGrid in ROS order (`ros[iy * n +
/// ix]`): first row the largest y, x along a row.
fn pgm(ros: &[i8], n: usize) -> Vec<u8> {
    let mut out = format!("P5\n{n} {n}\n255\n").into_bytes();
    for r in 0..n {
        let iy = n - 1 - r;
        out.extend(ros[iy * n..(iy + 1) * n].iter().map(|&v| trinary(v)));
    }
    out
}

/// A layer in the service's layout (row 0 the largest x, col 0 the
/// largest y) as a north-up image: `image[r][c]` holds x ascending along
/// `c`, y descending along `r`.
fn north_up(layer: &[f32], n: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(n * n);
    for r in 0..n {
        for c in 0..n {
            out.push(layer[(n - 1 - c) * n + r]);
        }
    }
    out
}

/// One IFD entry: tag, type, count and its value bytes.
struct Entry(u16, u16, u32, Vec<u8>);

fn shorts(tag: u16, v: &[u16]) -> Entry {
    Entry(
        tag,
        3,
        v.len() as u32,
        v.iter().flat_map(|x| x.to_le_bytes()).collect(),
    )
}
fn long(tag: u16, v: u32) -> Entry {
    Entry(tag, 4, 1, v.to_le_bytes().to_vec())
}
fn doubles(tag: u16, v: &[f64]) -> Entry {
    Entry(
        tag,
        12,
        v.len() as u32,
        v.iter().flat_map(|x| x.to_le_bytes()).collect(),
    )
}
fn ascii(tag: u16, s: &str) -> Entry {
    let mut b = s.as_bytes().to_vec();
    b.push(0);
    Entry(tag, 2, b.len() as u32, b)
}

/// A little-endian multi-page float32 GeoTIFF: one `n x n` page per
/// `(name, description, north-up values)`, each with the pixel size and
/// the top-left corner `(x_min, y_max)` (ModelPixelScale, ModelTiepoint,
/// a GeoKeyDirectory saying only PixelIsArea), GDAL_NODATA `nan`, one
/// strip per page.
fn geotiff(
    pages: &[(String, String, Vec<f32>)],
    n: usize,
    cell_m: f64,
    top_left: [f64; 2],
) -> anyhow::Result<Vec<u8>> {
    let bytes = n * n * 4;
    let total = 8 + pages.len() * (bytes + 512);
    anyhow::ensure!(
        total < u32::MAX as usize,
        "{n} x {n} cells x {} pages do not fit a TIFF (4 GiB)",
        pages.len()
    );
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"II*\0\0\0\0\0");
    let mut strips = Vec::with_capacity(pages.len());
    for (_, _, v) in pages {
        anyhow::ensure!(
            v.len() == n * n,
            "a page has {} values, the grid {} cells",
            v.len(),
            n * n
        );
        strips.push(out.len() as u32);
        out.extend(v.iter().flat_map(|x| x.to_le_bytes()));
    }
    let mut next_at = 4; // where the pointer to the next IFD goes
    let side = n as u32;
    for ((name, description, _), strip) in pages.iter().zip(strips) {
        let mut entries = vec![
            long(256, side),
            long(257, side),
            shorts(258, &[32]),
            shorts(259, &[1]),
            shorts(262, &[1]),
            ascii(270, description),
            long(273, strip),
            shorts(277, &[1]),
            long(278, side),
            long(279, bytes as u32),
            shorts(284, &[1]),
            ascii(285, name),
            shorts(339, &[3]),
            doubles(33550, &[cell_m, cell_m, 0.0]),
            doubles(33922, &[0.0, 0.0, 0.0, top_left[0], top_left[1], 0.0]),
            // GeoKeyDirectory v1.1.0, 1 key: GTRasterTypeGeoKey = RasterPixelIsArea
            shorts(34735, &[1, 1, 0, 1, 1025, 0, 1, 1]),
            ascii(42113, "nan"),
        ];
        entries.sort_by_key(|e| e.0);
        if out.len() % 2 == 1 {
            out.push(0);
        }
        let ifd = out.len();
        out[next_at..next_at + 4].copy_from_slice(&(ifd as u32).to_le_bytes());
        let mut values = ifd + 2 + 12 * entries.len() + 4;
        let mut tail = Vec::new();
        out.extend((entries.len() as u16).to_le_bytes());
        for Entry(tag, typ, count, v) in &entries {
            out.extend(tag.to_le_bytes());
            out.extend(typ.to_le_bytes());
            out.extend(count.to_le_bytes());
            if v.len() <= 4 {
                let mut inline = v.clone();
                inline.resize(4, 0);
                out.extend(inline);
            } else {
                out.extend((values as u32).to_le_bytes());
                tail.extend_from_slice(v);
                if tail.len() % 2 == 1 {
                    tail.push(0);
                }
                values = ifd + 2 + 12 * entries.len() + 4 + tail.len();
            }
        }
        next_at = out.len();
        out.extend([0u8; 4]);
        out.extend(tail);
    }
    anyhow::ensure!(out.len() < u32::MAX as usize, "the TIFF is over 4 GiB");
    Ok(out)
}

fn write(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    std::fs::write(path, bytes).map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))
}

/// Runs the export with a connected client; returns the summary.
pub async fn run(c: &mut Client, a: &MapExportArgs) -> anyhow::Result<serde_json::Value> {
    let status = |s: tonic::Status| anyhow::anyhow!("{:?}: {}", s.code(), s.message());
    let bbox = match &a.region {
        Some(text) => {
            let v = numbers("--region", text, 4)?;
            let v = v.first().filter(|_| v.len() == 1).ok_or_else(|| {
                anyhow::anyhow!("--region must be one box x_min,y_min,x_max,y_max (m)")
            })?;
            [v[0], v[1], v[2], v[3]]
        }
        None => {
            // the window's cells: the box of their centres
            let f = c.fused_map(&a.robot).await.map_err(status)?;
            let g = f
                .map
                .and_then(|m| m.grid)
                .ok_or_else(|| anyhow::anyhow!("the fused map of `{}` has no grid", a.robot))?;
            let h = (f64::from(g.cells_per_side) - 1.0) / 2.0 * g.cell_size_m;
            [
                g.centre_x_m - h,
                g.centre_y_m - h,
                g.centre_x_m + h,
                g.centre_y_m + h,
            ]
        }
    };
    let region = c
        .region(&a.robot, (bbox[0], bbox[1], bbox[2], bbox[3]), a.cell_m)
        .await
        .map_err(status)?;
    let map = region
        .map
        .ok_or_else(|| anyhow::anyhow!("the region answer has no map"))?;
    let grid = map
        .grid
        .ok_or_else(|| anyhow::anyhow!("the region answer has no grid"))?;
    let source = Source::Region(a.robot.clone(), bbox, a.cell_m);
    let req = pb::TraversabilityRequest {
        ros_layout: true,
        ..traversability_request(&source, &a.profile, a.risk, pb::CostEncoding::Occupancy)
    };
    let cost = c.query_traversability(req).await.map_err(status)?;
    let n = grid.cells_per_side as usize;
    anyhow::ensure!(
        cost.grid.as_ref() == Some(&grid) && cost.ros_layout && cost.occupancy.len() == n * n,
        "the cost map's grid {:?} is not the region's {grid:?}",
        cost.grid
    );
    let s = grid.cell_size_m;
    let half = f64::from(grid.cells_per_side) * s / 2.0;
    // to the nanometre: no -2.0000000000000004 in the files
    let tidy = |v: f64| (v * 1e9).round() / 1e9;
    let (x_min, y_min) = (tidy(grid.centre_x_m - half), tidy(grid.centre_y_m - half));
    let y_max = tidy(grid.centre_y_m + half);

    super::create_out_dir(&a.out)?;
    let stem = stem(&a.robot);
    let occupancy: Vec<i8> = cost.occupancy.iter().map(|&b| b as i8).collect();
    let image = pgm(&occupancy, n);
    let count = |p: u8| {
        image[image.len() - n * n..]
            .iter()
            .filter(|&&v| v == p)
            .count()
    };
    let pgm_path = a.out.join(format!("{stem}.pgm"));
    write(&pgm_path, &image)?;
    let yaml_path = a.out.join(format!("{stem}.yaml"));
    let yaml = format!(
        "# unrealnet query map-export: robot `{}`, profile {}, risk {}, map sequence {}\n\
         image: {stem}.pgm\nmode: trinary\nresolution: {}\norigin: [{}, {}, 0.0]\nnegate: 0\n\
         occupied_thresh: {OCCUPIED_THRESH}\nfree_thresh: {FREE_THRESH}\n",
        a.robot,
        cost.profile_name,
        cost.risk_tolerance,
        cost.sequence,
        yaml_f64(s),
        yaml_f64(x_min),
        yaml_f64(y_min),
    );
    write(&yaml_path, yaml.as_bytes())?;

    let cells = n * n;
    let mut pages = Vec::new();
    let mut layers = Vec::new();
    for stat in ["mean", "stddev"] {
        for l in &map.layers {
            let v = if stat == "mean" { &l.mean } else { &l.stddev };
            let v = if v.len() == cells {
                north_up(v, n)
            } else {
                vec![f32::NAN; cells]
            };
            layers.push(json!({ "page": pages.len(), "feature": l.name, "statistic": stat, "unit": l.unit }));
            pages.push((
                format!("{}_{stat}", l.name),
                format!("{} {stat} ({})", l.name, l.unit),
                v,
            ));
        }
    }
    let tif_path = a.out.join(format!("{stem}_features.tif"));
    write(&tif_path, &geotiff(&pages, n, s, [x_min, y_max])?)?;
    let json_path = a.out.join(format!("{stem}_features.json"));
    let observed = map.observed.iter().filter(|&&o| o != 0).count();
    let sidecar = json!({
        "robot_id": region.robot_id, "frame": "map", "image": format!("{stem}_features.tif"),
        "width": n, "height": n, "cell_size_m": s, "origin_xy_m": [x_min, y_min],
        "geotransform": [x_min, s, 0.0, y_max, 0.0, -s],
        "layout": "north-up: first row the largest y, x along a row (as the PGM)",
        "nodata": "NaN", "pages": layers, "box": bbox, "observed_cells": observed,
        "stamp_ns": region.stamp_ns, "sequence": region.sequence,
    });
    super::write_json(&json_path, &sidecar)?;
    Ok(json!({
        "robot_id": region.robot_id, "profile": cost.profile_name, "risk_tolerance": cost.risk_tolerance,
        "files": [yaml_path, pgm_path, tif_path, json_path],
        "resolution": s, "origin": [x_min, y_min], "cells_per_side": n, "box": bbox,
        "free": count(PGM_FREE), "occupied": count(PGM_OCCUPIED), "unknown": count(PGM_UNKNOWN),
        "observed_cells": observed, "sequence": region.sequence, "cost_sequence": cost.sequence,
        "region_ms": region.region_ms,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pgm_rows_are_flipped_and_trinary() {
        // ROS order: iy = 0 (min y) first; [-1, 0, 100, 99]
        let img = pgm(&[-1, 0, 100, 99], 2);
        let head = b"P5\n2 2\n255\n";
        assert_eq!(&img[..head.len()], head);
        // first row: iy = 1 -> 100 (occupied), 99 (inscribed: free)
        assert_eq!(&img[head.len()..], &[0, 254, 205, 254]);
    }

    #[test]
    fn north_up_puts_max_y_first_and_x_along_rows() {
        // service layout [row, col]: row 0 = max x, col 0 = max y
        // cells: (r0 c0) = (max x, max y) = 1, (r0 c1) = (max x, min y) = 2,
        //        (r1 c0) = (min x, max y) = 3, (r1 c1) = (min x, min y) = 4
        let img = north_up(&[1.0, 2.0, 3.0, 4.0], 2);
        // top row (max y): min x, max x; bottom row (min y)
        assert_eq!(img, vec![3.0, 1.0, 4.0, 2.0]);
    }

    #[test]
    fn geotiff_pages_chain_and_hold_values() {
        let pages = vec![
            (
                "a".to_string(),
                "a mean (m)".to_string(),
                vec![1.0f32, f32::NAN, 3.0, 4.0],
            ),
            ("b".to_string(), "b mean (m)".to_string(), vec![5.0f32; 4]),
        ];
        let t = geotiff(&pages, 2, 0.05, [-1.0, 2.0]).unwrap_or_default();
        let u32_at = |o: usize| u32::from_le_bytes([t[o], t[o + 1], t[o + 2], t[o + 3]]) as usize;
        assert_eq!(&t[..4], b"II*\0");
        let (mut ifd, mut seen) = (u32_at(4), 0);
        while ifd != 0 {
            let k = usize::from(u16::from_le_bytes([t[ifd], t[ifd + 1]]));
            let tags: Vec<u16> = (0..k)
                .map(|i| u16::from_le_bytes([t[ifd + 2 + 12 * i], t[ifd + 3 + 12 * i]]))
                .collect();
            assert!(tags.windows(2).all(|w| w[0] < w[1]) && tags.contains(&33922));
            let strip = (0..k)
                .find(|&i| tags[i] == 273)
                .map(|i| u32_at(ifd + 2 + 12 * i + 8));
            let first = strip.map(|s| f32::from_le_bytes([t[s], t[s + 1], t[s + 2], t[s + 3]]));
            assert_eq!(first, Some(pages[seen].2[0]));
            seen += 1;
            ifd = u32_at(ifd + 2 + 12 * k);
        }
        assert_eq!(seen, 2);
    }

    #[test]
    fn stems_and_yaml_numbers() {
        assert_eq!(stem("spot/1 a"), "spot_1_a");
        assert_eq!(stem(".."), "map");
        assert_eq!(yaml_f64(3.0), "3.0");
        assert_eq!(yaml_f64(-0.05), "-0.05");
    }
}
