//! libFuzzer target: the protobuf messages the front-ends decode from
//! untrusted bytes, by prost, and (with `--features convert`) their
//! conversion in src/api/convert.rs. The first input byte picks the message.
#![no_main]

use libfuzzer_sys::fuzz_target;
use prost::Message;
use unrealnet_proto::pb;

fuzz_target!(|data: &[u8]| {
    let Some((&which, body)) = data.split_first() else {
        return;
    };
    match which % 5 {
        0 => {
            let _ = pb::RobotCloud::decode(body);
        }
        1 => {
            let _ = pb::RobotPose::decode(body);
        }
        2 => {
            if let Ok(_m) = pb::TraversabilityRequest::decode(body) {
                #[cfg(feature = "convert")]
                {
                    let lim = unrealnet::config::LimitsConfig::default();
                    let _ = unrealnet::api::convert::query_from_pb(&_m, &lim);
                }
            }
        }
        3 => {
            let _ = pb::PredictFeaturesRequest::decode(body);
        }
        _ => {
            if let Ok(_m) = pb::SubscribeCostMapsRequest::decode(body) {
                #[cfg(feature = "convert")]
                {
                    let _ = unrealnet::api::convert::subscription_from_pb(&_m);
                }
            }
        }
    }
});
