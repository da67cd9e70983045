//! ROS 2 outputs over Zenoh (`[ros2]`): every robot's fused map as a
//! `nav_msgs/msg/OccupancyGrid` and a `grid_map_msgs/msg/GridMap` in the
//! robot's namespace, readable by a stock ROS 2 node without a bridge node
//! (the messages are built in [`crate::service::ros_out`]).
//!
//! For each robot `{robot}` and topic `{topic}` (`ros2.occupancy_topic`,
//! `ros2.grid_map_topic`):
//!
//! * **rmw_zenoh** (`ros2.rmw_zenoh`): the data key
//!   `{domain}/{robot}/{topic}/{dds type}/{RIHS01 hash}`, each sample with
//!   rmw_zenoh's attachment (sequence number, source timestamp, publisher
//!   gid); a liveliness token for the node (`ros2.node_name`) and one per
//!   publisher, so `ros2 topic list` and the graph see them. QoS
//!   (`ros2.transient_local`, default on): reliable, TRANSIENT_LOCAL, keep
//!   last 1, as ROS map topics are: each publisher is a zenoh-ext
//!   AdvancedPublisher with a cache of its latest map, publisher detection
//!   and sample-miss detection (a sporadic heartbeat), which is what
//!   rmw_zenoh's own transient-local publishers declare, so a
//!   transient-local subscriber that joins later (Nav2's StaticLayer by
//!   default) gets the latest map from the cache at once. Off: volatile,
//!   rmw_zenoh's default QoS (every field empty in the token), nothing
//!   kept. Zenoh QoS: congestion control BLOCK (a map is state: the latest
//!   one must arrive), priority DataLow (behind the service's other traffic).
//! * **zenoh-bridge-ros2dds** (`ros2.bridge`): the bare key
//!   `{bridge_prefix/}{robot}/{topic}`, same payload, no attachment.
//!
//! A robot's maps go out after updates of its fused map, at most
//! `ros2.max_rate_hz` times a second (updates in between fold into the
//! next publication, which carries the latest map), and only while some
//! subscriber matches (Zenoh's matching status): a fleet nobody reads costs
//! no map encoding. A robot's publishers and tokens are declared at its
//! first fused scan.

use crate::config::Ros2Config;
use crate::error::{Error, Result};
use crate::ros::rmw::{self, RosType};
use crate::service::Service;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;
use zenoh_ext::{AdvancedPublisherBuilderExt, CacheConfig, MissDetectionConfig};

/// rmw_zenoh node id of the service's node in its tokens.
const NODE_ID: u64 = 0;

/// Maps are state: the latest must arrive, so a publication waits for a
/// congested link (only this robot's ROS task waits; the next map folds the
/// updates in between) instead of being dropped, as Zenoh's default does.
const CONGESTION: zenoh::qos::CongestionControl = zenoh::qos::CongestionControl::Block;
/// Below clouds, poses and cost maps: a 2.4 MB GridMap does not hold them up.
const PRIORITY: zenoh::qos::Priority = zenoh::qos::Priority::DataLow;

/// How often a robot whose map found no readers looks for them again.
const READER_POLL: Duration = Duration::from_millis(500);

/// Period of a transient-local publisher's sporadic heartbeat (sent only
/// when a new map went out since the last one), from which a subscriber
/// that lost the last sample recovers it from the cache.
const HEARTBEAT: Duration = Duration::from_secs(1);

/// Entity ids of publishers in this process's tokens (the node is 0).
static NEXT_ENTITY_ID: AtomicU64 = AtomicU64::new(1);

/// One output topic of one robot: its publishers and, for rmw_zenoh, its
/// liveliness token and attachment state.
struct Output {
    ros: Option<RosOutput>,
    bridge: Option<zenoh::pubsub::Publisher<'static>>,
    kind: &'static str,
}

struct RosOutput {
    publisher: zenoh_ext::AdvancedPublisher<'static>,
    _token: zenoh::liveliness::LivelinessToken,
    gid: [u8; 16],
    sequence: i64,
}

fn zerr(what: String) -> impl FnOnce(Box<dyn std::error::Error + Send + Sync>) -> Error {
    move |e| Error::Unavailable {
        what: format!("zenoh: {what}: {e}"),
    }
}

impl Output {
    async fn declare(
        session: &zenoh::Session,
        cfg: &Ros2Config,
        robot: &str,
        topic: &str,
        ty: &'static RosType,
        kind: &'static str,
    ) -> Result<Self> {
        let full_topic = format!("{robot}/{topic}");
        let ros = if cfg.rmw_zenoh {
            let key = rmw::data_key(cfg.domain_id, &full_topic, ty);
            let builder = session
                .declare_publisher(key.clone())
                .congestion_control(CONGESTION)
                .priority(PRIORITY);
            let (builder, qos) = if cfg.transient_local {
                let b = builder
                    .cache(CacheConfig::default().max_samples(1))
                    .sample_miss_detection(
                        MissDetectionConfig::default().sporadic_heartbeat(HEARTBEAT),
                    )
                    .publisher_detection();
                (b, rmw::TRANSIENT_LOCAL_QOS)
            } else {
                (builder.advanced(), rmw::DEFAULT_QOS)
            };
            let publisher = builder
                .await
                .map_err(zerr(format!("cannot declare a publisher on `{key}`")))?;
            let zid = session.zid().to_string();
            let node = rmw::RmwNode {
                domain_id: cfg.domain_id,
                zid: &zid,
                node_id: NODE_ID,
                node_name: &cfg.node_name,
            };
            let entity_id = NEXT_ENTITY_ID.fetch_add(1, Ordering::Relaxed);
            let token_key = rmw::publisher_token(&node, entity_id, &full_topic, ty, qos);
            let token = session
                .liveliness()
                .declare_token(token_key.clone())
                .await
                .map_err(zerr(format!("cannot declare the token `{token_key}`")))?;
            Some(RosOutput {
                publisher,
                _token: token,
                gid: rmw::gid_of(&token_key),
                sequence: 0,
            })
        } else {
            None
        };
        let bridge = if cfg.bridge {
            let key = cfg.bridge_key(robot, topic);
            Some(
                session
                    .declare_publisher(key.clone())
                    .congestion_control(CONGESTION)
                    .priority(PRIORITY)
                    .await
                    .map_err(zerr(format!("cannot declare a publisher on `{key}`")))?,
            )
        } else {
            None
        };
        Ok(Self { ros, bridge, kind })
    }

    /// Whether any subscriber matches one of the output's keys (Zenoh's
    /// matching status; a failed lookup counts as yes).
    async fn has_readers(&self) -> bool {
        let matching =
            |m: zenoh::Result<zenoh::matching::MatchingStatus>| m.map_or(true, |m| m.matching());
        if let Some(r) = &self.ros
            && matching(r.publisher.matching_status().await)
        {
            return true;
        }
        if let Some(b) = &self.bridge
            && matching(b.matching_status().await)
        {
            return true;
        }
        false
    }

    async fn put(&mut self, svc: &Service, payload: &[u8]) -> Result<()> {
        if let Some(r) = &mut self.ros {
            r.sequence += 1;
            let now_ns = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX));
            let attachment = rmw::attachment(r.sequence, now_ns, r.gid);
            r.publisher
                .put(payload.to_vec())
                .attachment(attachment.to_vec())
                .await
                .map_err(zerr(format!("put on `{}`", r.publisher.key_expr())))?;
        }
        if let Some(b) = &self.bridge {
            b.put(payload.to_vec())
                .await
                .map_err(zerr(format!("put on `{}`", b.key_expr())))?;
        }
        svc.metrics
            .ros_published
            .get_or_create(&crate::service::metrics::KindLabel {
                kind: self.kind.to_string(),
            })
            .inc();
        Ok(())
    }
}

/// The service's node token; held for the session's life.
pub async fn declare_node(
    session: &zenoh::Session,
    cfg: &Ros2Config,
) -> Result<Option<zenoh::liveliness::LivelinessToken>> {
    if !cfg.rmw_zenoh {
        return Ok(None);
    }
    let key = rmw::node_token(cfg.domain_id, &session.zid().to_string(), &cfg.node_name);
    session
        .liveliness()
        .declare_token(key.clone())
        .await
        .map(Some)
        .map_err(zerr(format!("cannot declare the node token `{key}`")))
}

/// The OccupancyGrid and GridMap outputs of `robot_id`.
async fn declare_outputs(
    session: &zenoh::Session,
    cfg: &Ros2Config,
    robot_id: &str,
) -> Result<(Output, Output)> {
    Ok((
        Output::declare(
            session,
            cfg,
            robot_id,
            &cfg.occupancy_topic,
            &rmw::OCCUPANCY_GRID,
            "occupancy_grid",
        )
        .await?,
        Output::declare(
            session,
            cfg,
            robot_id,
            &cfg.grid_map_topic,
            &rmw::GRID_MAP,
            "grid_map",
        )
        .await?,
    ))
}

/// Publishes `robot_id`'s maps after its updates until the robot goes away,
/// while anyone subscribes to them.
pub async fn publish_robot(svc: Arc<Service>, session: zenoh::Session, robot_id: String) {
    let cfg = svc.config().ros2.clone();
    let Ok(mut updates) = svc.subscribe(&robot_id) else {
        return;
    };
    // a map restored from a checkpoint is published at once, not at the
    // robot's next scan (a map server joining after a restart gets it)
    if *updates.borrow() > 0 {
        updates.mark_changed();
    }
    // declared at the first update: an id none of whose scans is fused
    // (a typo, a flood) gets no topics and no tokens
    let mut outputs: Option<(Output, Output)> = None;
    let period = Duration::from_secs_f64(1.0 / cfg.max_rate_hz);
    let mut last: Option<tokio::time::Instant> = None;
    // a map not yet sent for want of readers: looked at again every
    // READER_POLL, so a subscriber that joins gets the current map soon
    // even when the robot has stopped
    let mut unsent = false;
    loop {
        if unsent {
            tokio::select! {
                changed = updates.changed() => if changed.is_err() { return },
                () = tokio::time::sleep(READER_POLL) => {}
            }
        } else if updates.changed().await.is_err() {
            return;
        }
        if let Some(t) = last {
            tokio::time::sleep_until(t + period).await;
        }
        // what arrived while waiting is in the map taken now
        updates.borrow_and_update();
        if outputs.is_none() {
            match declare_outputs(&session, &cfg, &robot_id).await {
                Ok(o) => outputs = Some(o),
                Err(e) => {
                    tracing::warn!(robot = %robot_id, "ROS 2 outputs not started: {e}");
                    return;
                }
            }
        }
        let Some((occupancy, grid_map)) = outputs.as_mut() else {
            return;
        };
        // nobody reads either topic: no map is computed or sent
        if !(occupancy.has_readers().await || grid_map.has_readers().await) {
            unsent = true;
            continue;
        }
        unsent = false;
        last = Some(tokio::time::Instant::now());
        let (s2, id) = (svc.clone(), robot_id.clone());
        let maps = match tokio::task::spawn_blocking(move || s2.ros_maps(&id)).await {
            Ok(Ok(m)) => m,
            Ok(Err(e)) => {
                tracing::warn!(robot = %robot_id, "ROS 2 maps: {}", super::status::public_message(&e));
                continue;
            }
            Err(e) => {
                tracing::error!(robot = %robot_id, "ROS 2 map task failed: {e}");
                continue;
            }
        };
        for (out, bytes) in [
            (occupancy, &maps.occupancy_grid),
            (grid_map, &maps.grid_map),
        ] {
            if let Err(e) = out.put(&svc, bytes).await {
                tracing::warn!(robot = %robot_id, "ROS 2 publication failed: {e}");
            }
        }
    }
}
