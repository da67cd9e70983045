//! Point clouds as the pipeline sees them.

use crate::error::{Error, Result};
use nalgebra::{Isometry3, Point3};

/// An unorganised point cloud.
///
/// Coordinates are metres in the frame the cloud was captured or stored in
/// (for a sensor: x forward, y left, z up, origin at the sensor). Points are
/// kept as `f32` triples, the precision every lidar and scanner format here
/// stores; maths that accumulates over many points promotes to `f64`.
///
/// Valid by construction: the intensity channel, when there is one, has a
/// value per point ([`PointCloud::with_intensity`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    /// Point positions `[x, y, z]` in metres.
    pub(crate) xyz: Vec<[f32; 3]>,
    /// Per-point intensity or reflectivity in the source's own unit, when the
    /// source has one; same length as `xyz`.
    pub(crate) intensity: Option<Vec<f32>>,
}

impl PointCloud {
    /// A cloud of positions only.
    pub fn from_xyz(xyz: Vec<[f32; 3]>) -> Self {
        Self {
            xyz,
            intensity: None,
        }
    }

    /// A cloud with an intensity per point, refused when the lengths differ.
    pub fn with_intensity(xyz: Vec<[f32; 3]>, intensity: Vec<f32>) -> Result<Self> {
        if intensity.len() != xyz.len() {
            return Err(Error::invalid(
                "intensity",
                format!("has {} values for {} points", intensity.len(), xyz.len()),
            ));
        }
        Ok(Self {
            xyz,
            intensity: Some(intensity),
        })
    }

    /// Point positions `[x, y, z]`, m.
    pub fn xyz(&self) -> &[[f32; 3]] {
        &self.xyz
    }

    /// Point positions, mutable (the count stays).
    pub fn xyz_mut(&mut self) -> &mut [[f32; 3]] {
        &mut self.xyz
    }

    /// Per-point intensity, when the source had one.
    pub fn intensity(&self) -> Option<&[f32]> {
        self.intensity.as_deref()
    }

    /// The positions, the cloud consumed.
    pub fn into_xyz(self) -> Vec<[f32; 3]> {
        self.xyz
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.xyz.len()
    }

    /// True when the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.xyz.is_empty()
    }

    /// Refuses a cloud holding a NaN or infinite coordinate, naming the first
    /// such point, or whose intensity channel has the wrong length.
    pub fn check_finite(&self) -> Result<()> {
        if let Some(i) = self
            .xyz
            .iter()
            .position(|p| !(p[0].is_finite() && p[1].is_finite() && p[2].is_finite()))
        {
            let p = self.xyz[i];
            return Err(Error::invalid(
                format!("points[{i}]"),
                format!(
                    "coordinates must be finite, got ({}, {}, {}); {} of {} points are non-finite",
                    p[0],
                    p[1],
                    p[2],
                    self.count_nonfinite(),
                    self.len()
                ),
            ));
        }
        if let Some(intensity) = &self.intensity
            && intensity.len() != self.xyz.len()
        {
            return Err(Error::invalid(
                "intensity",
                format!(
                    "has {} values for {} points",
                    intensity.len(),
                    self.xyz.len()
                ),
            ));
        }
        Ok(())
    }

    /// Number of points with a NaN or infinite coordinate.
    pub fn count_nonfinite(&self) -> usize {
        self.xyz
            .iter()
            .filter(|p| !(p[0].is_finite() && p[1].is_finite() && p[2].is_finite()))
            .count()
    }

    /// Removes points with a non-finite coordinate and returns how many were
    /// removed, so the caller can report it.
    pub fn remove_nonfinite(&mut self) -> usize {
        let before = self.xyz.len();
        self.retain(|p| p[0].is_finite() && p[1].is_finite() && p[2].is_finite());
        before - self.xyz.len()
    }

    /// Keeps the points for which `keep` holds (intensities stay with their
    /// points), in order.
    pub fn retain(&mut self, keep: impl Fn(&[f32; 3]) -> bool) {
        let keep: Vec<bool> = self.xyz.iter().map(&keep).collect();
        let mut k = keep.iter();
        self.xyz.retain(|_| *k.next().unwrap_or(&false));
        if let Some(intensity) = &mut self.intensity {
            let mut k = keep.iter();
            intensity.retain(|_| *k.next().unwrap_or(&false));
        }
    }

    /// The cloud expressed in another frame: `p_target = target_from_source * p`.
    pub fn transformed(&self, target_from_source: &Isometry3<f64>) -> PointCloud {
        let xyz = self
            .xyz
            .iter()
            .map(|p| {
                let q = target_from_source
                    * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                [q.x as f32, q.y as f32, q.z as f32]
            })
            .collect();
        PointCloud {
            xyz,
            intensity: self.intensity.clone(),
        }
    }
}
