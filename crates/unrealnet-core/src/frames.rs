//! Frames shared by the simulator and the service.
//!
//! * sensor `S`: the lidar's own frame (x forward, y left, z up, origin at
//!   the optical centre);
//! * gravity-aligned `G`: origin at the sensor, z up along gravity, x the
//!   sensor's forward direction projected on the horizontal (the sensor's
//!   roll and pitch removed, its yaw kept as the frame's heading). The
//!   network's input and output grids live in `G`;
//! * world or map `W`: the frame the robot's poses are given in (z up).
//!
//! Poses are `target_from_source`: `p_W = world_from_sensor * p_S`.

use nalgebra::{Isometry3, UnitQuaternion};

/// The rotation from the sensor frame to its gravity-aligned frame `G`
/// (removes roll and pitch, keeps nothing of yaw): `p_G = level * p_S`.
pub fn level_from_sensor(world_from_sensor: &Isometry3<f64>) -> UnitQuaternion<f64> {
    let (_, _, yaw) = world_from_sensor.rotation.euler_angles();
    UnitQuaternion::from_euler_angles(0.0, 0.0, -yaw) * world_from_sensor.rotation
}

/// The pose of `G` in the world: the sensor's position and yaw only.
pub fn world_from_gravity_aligned(world_from_sensor: &Isometry3<f64>) -> Isometry3<f64> {
    let (_, _, yaw) = world_from_sensor.rotation.euler_angles();
    Isometry3::from_parts(
        world_from_sensor.translation,
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn levelling_removes_roll_and_pitch_and_keeps_position_and_yaw() {
        let pose = Isometry3::from_parts(
            Vector3::new(1.0, -2.0, 0.5).into(),
            UnitQuaternion::from_euler_angles(0.1, -0.2, 0.7),
        );
        // G's z axis is the world's: a point straight up in the world is
        // straight up in G.
        let up_in_sensor = pose.rotation.inverse() * Vector3::z();
        let up_in_g = level_from_sensor(&pose) * up_in_sensor;
        assert!((up_in_g - Vector3::z()).norm() < 1e-12);
        let g = world_from_gravity_aligned(&pose);
        assert_eq!(g.translation, pose.translation);
        let (r, p, y) = g.rotation.euler_angles();
        assert!(r.abs() < 1e-12 && p.abs() < 1e-12 && (y - 0.7).abs() < 1e-12);
        // W <- G <- S composes to W <- S
        let recomposed = g.rotation * level_from_sensor(&pose);
        assert!(recomposed.angle_to(&pose.rotation) < 1e-12);
    }
}
