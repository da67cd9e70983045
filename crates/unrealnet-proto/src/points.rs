//! Decoding a robot's scan (`RobotCloud`) without prost's per-value loop
//! over its points.
//!
//! prost decodes a packed `repeated float` value by value, pushing each
//! onto a vector it never reserves: a 107k-point scan (323k floats, 1.3 MB)
//! costs about 0.9 ms of loop and about 19 reallocations that copy the
//! points again. [`decode_robot_cloud`] finds the one packed `xyz_m` field
//! in the wire bytes, lets prost decode the rest of the message (a few
//! hundred bytes: the message with that field cut out) and converts the
//! points in one pass into a vector of the exact size.
//!
//! The result is the message `RobotCloud::decode` gives, or its error. Any
//! layout other than the one every encoder writes (the `cloud` field or its
//! `xyz_m` more than once, `xyz_m` unpacked, a group, a truncated field)
//! is decoded by prost itself, so the fast path never has to reproduce
//! protobuf's merge rules.

use crate::pb;
use prost::Message;

/// `RobotCloud.cloud` and `PointCloud.xyz_m`.
const CLOUD_FIELD: u64 = 2;
const XYZ_FIELD: u64 = 1;
const LENGTH_DELIMITED: u64 = 2;

/// `RobotCloud::decode(payload)`, with the points converted in one pass.
pub fn decode_robot_cloud(payload: &[u8]) -> Result<pb::RobotCloud, prost::DecodeError> {
    match split(payload) {
        Some(parts) => decode_split(payload, &parts),
        None => pb::RobotCloud::decode(payload),
    }
}

/// Byte ranges of the `cloud` field (key included) holding the message's
/// one packed `xyz_m` field, and of that field (key included) and its
/// values. A message may carry `cloud` more than once (protobuf merges
/// them: a message sent in parts, as `unrealnet loadtest`'s robots send
/// theirs); `xyz_m` must appear exactly once over all of them.
struct Parts {
    cloud_field: std::ops::Range<usize>,
    cloud_value: std::ops::Range<usize>,
    xyz_field: std::ops::Range<usize>,
    xyz_values: std::ops::Range<usize>,
}

fn split(payload: &[u8]) -> Option<Parts> {
    let mut parts = None;
    for f in Fields::new(payload, 0..payload.len()) {
        let cloud = f?;
        if cloud.number != CLOUD_FIELD {
            continue;
        }
        if cloud.wire_type != LENGTH_DELIMITED {
            return None;
        }
        for f in Fields::new(payload, cloud.value.clone()) {
            let xyz = f?;
            if xyz.number == XYZ_FIELD {
                if parts.is_some() || xyz.wire_type != LENGTH_DELIMITED || xyz.value.len() % 4 != 0
                {
                    return None;
                }
                parts = Some(Parts {
                    cloud_field: cloud.field.clone(),
                    cloud_value: cloud.value.clone(),
                    xyz_field: xyz.field,
                    xyz_values: xyz.value,
                });
            }
        }
    }
    parts
}

fn decode_split(payload: &[u8], p: &Parts) -> Result<pb::RobotCloud, prost::DecodeError> {
    // the message with xyz_m cut out of its cloud
    let rest_of_cloud = (p.cloud_value.end - p.cloud_value.start) - p.xyz_field.len();
    let mut skeleton = Vec::with_capacity(payload.len() - p.xyz_field.len());
    skeleton.extend_from_slice(&payload[..p.cloud_field.start]);
    prost::encoding::encode_key(
        CLOUD_FIELD as u32,
        prost::encoding::WireType::LengthDelimited,
        &mut skeleton,
    );
    prost::encoding::encode_varint(rest_of_cloud as u64, &mut skeleton);
    skeleton.extend_from_slice(&payload[p.cloud_value.start..p.xyz_field.start]);
    skeleton.extend_from_slice(&payload[p.xyz_field.end..p.cloud_value.end]);
    skeleton.extend_from_slice(&payload[p.cloud_field.end..]);
    // an error anywhere is reported as prost reports it on the whole message
    let Ok(mut msg) = pb::RobotCloud::decode(skeleton.as_slice()) else {
        return pb::RobotCloud::decode(payload);
    };
    let cloud = msg.cloud.get_or_insert_with(Default::default);
    cloud.xyz_m = payload[p.xyz_values.clone()]
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    Ok(msg)
}

/// One field: its number, wire type, the bytes of the whole field and of
/// its value (length-delimited: without the length).
struct Field {
    number: u64,
    wire_type: u64,
    field: std::ops::Range<usize>,
    value: std::ops::Range<usize>,
}

/// The fields in `range` of `buf`; `None` for anything this reader does not
/// take apart (a group, a bad varint, a field past the end).
struct Fields<'a> {
    buf: &'a [u8],
    at: usize,
    end: usize,
}

impl<'a> Fields<'a> {
    fn new(buf: &'a [u8], range: std::ops::Range<usize>) -> Self {
        Self {
            buf,
            at: range.start,
            end: range.end,
        }
    }

    fn varint(&mut self) -> Option<u64> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let b = *self.buf[..self.end].get(self.at)?;
            self.at += 1;
            v |= u64::from(b & 0x7f) << shift;
            if b < 0x80 {
                return Some(v);
            }
        }
        None
    }

    fn field(&mut self) -> Option<Field> {
        let start = self.at;
        let key = self.varint()?;
        let (number, wire_type) = (key >> 3, key & 7);
        let len = match wire_type {
            0 => {
                self.varint()?;
                0
            }
            1 => 8,
            LENGTH_DELIMITED => usize::try_from(self.varint()?).ok()?,
            5 => 4,
            _ => return None,
        };
        let value_start = self.at;
        let value_end = value_start.checked_add(len).filter(|&e| e <= self.end)?;
        self.at = value_end;
        (number != 0).then_some(Field {
            number,
            wire_type,
            field: start..value_end,
            value: value_start..value_end,
        })
    }
}

impl Iterator for Fields<'_> {
    type Item = Option<Field>;

    fn next(&mut self) -> Option<Self::Item> {
        (self.at < self.end).then(|| self.field())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scan(points: usize) -> pb::RobotCloud {
        pb::RobotCloud {
            robot_id: "spot-1".into(),
            cloud: Some(pb::PointCloud {
                xyz_m: (0..points * 3)
                    .map(|k| (k as f32 * 0.37).sin() * 9.0)
                    .collect(),
                stamp_ns: 1_700_000_000_123,
                frame_id: "os_sensor".into(),
            }),
            map_from_sensor: Some(pb::Pose {
                x_m: 1.5,
                qw: 1.0,
                ..Default::default()
            }),
            sequence: 42,
            map_from_sensor_covariance: (0..36).map(f64::from).collect(),
        }
    }

    fn same(bytes: &[u8]) {
        let want = pb::RobotCloud::decode(bytes);
        let got = decode_robot_cloud(bytes);
        match (want, got) {
            (Ok(mut w), Ok(mut g)) => {
                // the points bit for bit (NaN is not equal to itself), then
                // the rest
                let bits = |m: &mut pb::RobotCloud| -> Vec<u32> {
                    let xyz = m.cloud.as_mut().map(|c| std::mem::take(&mut c.xyz_m));
                    xyz.into_iter().flatten().map(f32::to_bits).collect()
                };
                assert_eq!(bits(&mut w), bits(&mut g));
                assert_eq!(w, g);
            }
            (Err(w), Err(g)) => assert_eq!(w.to_string(), g.to_string()),
            (w, g) => panic!("prost {w:?}, fast {g:?}"),
        }
    }

    #[test]
    fn the_message_prost_decodes() {
        for points in [0, 1, 1000, 40_000] {
            let bytes = scan(points).encode_to_vec();
            assert!(points == 0 || split(&bytes).is_some(), "fast path taken");
            same(&bytes);
        }
        // NaN and infinite values keep their bits (the service refuses them
        // later, naming the point)
        let mut m = scan(3);
        m.cloud.as_mut().unwrap().xyz_m[4] = f32::NAN;
        m.cloud.as_mut().unwrap().xyz_m[5] = f32::NEG_INFINITY;
        same(&m.encode_to_vec());
        // no cloud; a cloud without points
        same(&pb::RobotCloud::default().encode_to_vec());
        let mut m = scan(0);
        m.cloud.as_mut().unwrap().xyz_m.clear();
        same(&m.encode_to_vec());
    }

    /// A message in two parts, the points in one and the other fields in
    /// the other (how `unrealnet loadtest`'s robots send a scan without
    /// re-encoding the points): the points appear once, so the fast path
    /// takes it, and the later part's stamp and frame win as in prost.
    #[test]
    fn a_message_in_parts_with_the_points_once() {
        let points = pb::RobotCloud {
            cloud: Some(pb::PointCloud {
                xyz_m: (0..300).map(|k| k as f32 * 0.01).collect(),
                stamp_ns: 5,
                ..Default::default()
            }),
            ..Default::default()
        };
        let mut rest = scan(0);
        rest.cloud.as_mut().unwrap().xyz_m.clear();
        for parts in [[&points, &rest], [&rest, &points]] {
            let bytes: Vec<u8> = parts.iter().flat_map(|m| m.encode_to_vec()).collect();
            assert!(split(&bytes).is_some(), "fast path taken");
            same(&bytes);
        }
    }

    #[test]
    fn other_layouts_are_left_to_prost() {
        let one = scan(10).encode_to_vec();
        // a message sent in two parts merges: the cloud twice, so xyz_m's
        // values concatenate and the later stamp wins
        let mut two = one.clone();
        two.extend_from_slice(&scan(5).encode_to_vec());
        assert!(split(&two).is_none());
        same(&two);
        // xyz_m unpacked (a float per key), beside a packed run
        let mut cloud = Vec::new();
        for v in [1.0f32, 2.0, 3.0] {
            prost::encoding::float::encode(XYZ_FIELD as u32, &v, &mut cloud);
        }
        prost::encoding::float::encode_packed(XYZ_FIELD as u32, &[4.0, 5.0, 6.0], &mut cloud);
        let mut msg = Vec::new();
        prost::encoding::bytes::encode(CLOUD_FIELD as u32, &cloud, &mut msg);
        assert!(split(&msg).is_none());
        same(&msg);
        // unknown fields around and inside the cloud are skipped alike
        let mut odd = Vec::new();
        prost::encoding::uint64::encode(99, &7, &mut odd);
        let mut cloud = Vec::new();
        prost::encoding::string::encode(77, &"x".to_string(), &mut cloud);
        prost::encoding::float::encode_packed(XYZ_FIELD as u32, &[1.0, 2.0, 3.0], &mut cloud);
        prost::encoding::fixed32::encode(78, &5, &mut cloud);
        prost::encoding::bytes::encode(CLOUD_FIELD as u32, &cloud, &mut odd);
        prost::encoding::double::encode(98, &1.0, &mut odd);
        assert!(split(&odd).is_some());
        same(&odd);
    }

    #[test]
    fn broken_bytes_give_prosts_error() {
        let bytes = scan(100).encode_to_vec();
        for cut in [1, 5, 20, bytes.len() / 2, bytes.len() - 1] {
            same(&bytes[..cut]);
        }
        // the points' length not a multiple of 4
        let mut cloud = Vec::new();
        prost::encoding::bytes::encode(XYZ_FIELD as u32, &vec![0u8; 7], &mut cloud);
        let mut msg = Vec::new();
        prost::encoding::bytes::encode(CLOUD_FIELD as u32, &cloud, &mut msg);
        same(&msg);
        // garbage
        same(&[0xff; 32]);
        same(&[0x12, 0x80]);
    }
}
