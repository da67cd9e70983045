//! Zenoh access control generated from the tokens file, so that a Zenoh
//! peer is held to the same robots as a gRPC or HTTP caller.
//!
//! With `[auth]` on and the service's own Zenoh session listening with a
//! login (`transport.auth.usrpwd`) or client certificates (mTLS), the
//! session gets Zenoh's `access_control` built here, default deny:
//!
//! * A Zenoh **subject** is a tokens-file entry's `name`: a peer whose login
//!   user name, or whose client certificate's common name, equals the
//!   entry's `name` has that entry's role and robots. A peer that matches
//!   no entry (it knows the Zenoh password but has no tokens-file entry) is
//!   allowed nothing.
//! * **robot** role, robots `G` (ids or globs; `fleet-a-*` becomes the key
//!   chunk `fleet-a-$*`): may put `{p}/robots/{g}/cloud` and `/pose` and its
//!   ROS 2 inputs (rmw_zenoh `*/{g}/**/{input type}/*`, bridge
//!   `{g}/{topic}`; the un-namespaced default topics when `G` covers
//!   `zenoh.ros_default_robot`); may
//!   subscribe to and receive only its own cost map and ROS 2 outputs (and
//!   their transient-local history, the `@adv` keys below them).
//! * **planner**: subscribes to and receives every robot's cost map and
//!   ROS 2 outputs; never puts.
//! * **admin**: everything.
//! * every subject: the cost-map and path queries (`{p}/query/costmap`,
//!   `{p}/query/path`) and their replies.
//!   The query's payload names the robot and carries no token, so Zenoh
//!   reads are not confined by robot (as in deploy/zenoh/router-acl.json5).
//!
//! Everything a message from a peer is dropped for happens inside Zenoh, at
//! the session's ingress: a put for a robot outside the sender's scope
//! never reaches a subscriber callback. A `zenoh.config_file` that turns on
//! its own `access_control` keeps it, and nothing is generated.
use crate::config::ZenohConfig;
use crate::ros::keys::TopicKind;
use crate::service::auth::{Principal, Role};
use crate::zenoh_ros::DEFAULT_TOPICS;
use serde_json::{Value, json};

/// Zenoh's key-expression form of a robot glob: a whole `*` stays a chunk
/// wildcard, a `*` inside an id becomes `$*` (robot ids have no `/`).
fn robot_chunk(glob: &str) -> String {
    if glob == "*" {
        "*".into()
    } else {
        glob.replace('*', "$*")
    }
}

/// A robot's ROS 2 input keys, exactly the shapes the service subscribes
/// to ([`crate::zenoh_ros::subscriptions`]): rmw_zenoh's
/// `{domain}/{g}/.../{dds type}/{hash}` for the input types, and the
/// bridge's `{g}/{topic}` for the default topic names. (No wider: a robot
/// glob that matches `robots` must not match `{p}/robots/...`.)
fn ros_inputs(g: &str) -> Vec<String> {
    let rmw = TopicKind::ALL
        .iter()
        .map(|k| format!("*/{g}/**/{}/*", k.dds_type()));
    let bridge = DEFAULT_TOPICS.iter().map(|t| format!("{g}/{t}"));
    rmw.chain(bridge).collect()
}

/// The un-namespaced ROS 2 input topics (whose robot is
/// `zenoh.ros_default_robot`): rmw_zenoh `{domain}/{topic}/{type}/{hash}`
/// and the bridge's bare `{topic}`.
fn default_ros_topics() -> Vec<String> {
    DEFAULT_TOPICS
        .iter()
        .flat_map(|t| [format!("*/{t}/*/*"), (*t).to_string()])
        .collect()
}

/// What a robot chunk `g` (or `*` for every robot) may read: its cost map
/// and ROS 2 outputs.
fn outputs(p: &str, g: &str) -> Vec<String> {
    vec![
        format!("{p}/robots/{g}/costmap"),
        format!("*/{g}/traversability/**"),
        format!("{g}/traversability/**"),
    ]
}

fn rule(id: String, messages: &[&str], flow: &str, keys: Vec<String>) -> Value {
    json!({
        "id": id,
        "messages": messages,
        "flows": [flow],
        "permission": "allow",
        "key_exprs": keys,
    })
}

/// The rules of one principal (ids prefixed `{n}-`, `n` its index).
fn principal_rules(n: usize, who: &Principal, cfg: &ZenohConfig) -> Vec<Value> {
    let p = cfg.key_prefix.as_str();
    let chunks: Vec<String> = match who.role {
        Role::Robot => who.robots.iter().map(|g| robot_chunk(g)).collect(),
        Role::Planner | Role::Admin => vec!["*".into()],
    };
    let id = |what: &str| format!("{n}-{what}");
    if who.role == Role::Admin {
        let all = [
            "put",
            "delete",
            "declare_subscriber",
            "query",
            "declare_queryable",
            "reply",
            "liveliness_token",
            "declare_liveliness_subscriber",
            "liveliness_query",
        ];
        let keys = vec!["**".into(), "**/@adv/**".into(), "@ros2_lv/**".into()];
        return vec![
            rule(id("admin-in"), &all, "ingress", keys.clone()),
            rule(id("admin-out"), &all, "egress", keys),
        ];
    }
    let reads: Vec<String> = chunks.iter().flat_map(|g| outputs(p, g)).collect();
    let history: Vec<String> = chunks
        .iter()
        .map(|g| format!("*/{g}/traversability/**/@adv/**"))
        .collect();
    let mut rules = vec![
        rule(
            id("subscribes"),
            &["declare_subscriber"],
            "ingress",
            reads.clone(),
        ),
        rule(id("receives"), &["put"], "egress", reads.clone()),
        rule(
            id("reads-ros2-history"),
            &[
                "query",
                "declare_subscriber",
                "liveliness_token",
                "declare_liveliness_subscriber",
                "liveliness_query",
            ],
            "ingress",
            history.clone(),
        ),
        rule(
            id("gets-ros2-history"),
            &["reply", "put", "liveliness_token"],
            "egress",
            history.into_iter().chain(reads).collect(),
        ),
    ];
    if who.role == Role::Robot {
        let mut puts: Vec<String> = chunks
            .iter()
            .flat_map(|g| {
                [
                    format!("{p}/robots/{g}/cloud"),
                    format!("{p}/robots/{g}/pose"),
                ]
                .into_iter()
                .chain(ros_inputs(g))
            })
            .collect();
        if who.covers(&cfg.ros_default_robot) {
            puts.extend(default_ros_topics());
        }
        rules.push(rule(id("publishes"), &["put"], "ingress", puts));
    }
    rules
}

/// Zenoh's `access_control` section for `principals` (the tokens file)
/// over the service's keys (`cfg`): the module doc's rules, default deny.
pub fn access_control(principals: &[Principal], cfg: &ZenohConfig) -> Value {
    let p = cfg.key_prefix.as_str();
    let queries = vec![format!("{p}/query/costmap"), format!("{p}/query/path")];
    let mut rules = vec![
        rule("all-query".into(), &["query"], "ingress", queries.clone()),
        rule("all-reply".into(), &["reply"], "egress", queries),
        // the service's own declarations, so that peers route to it: its
        // subscribers, queryable, liveliness tokens and history caches
        rule(
            "all-learn-service".into(),
            &[
                "declare_subscriber",
                "declare_queryable",
                "liveliness_token",
                "declare_liveliness_subscriber",
            ],
            "egress",
            vec!["**".into(), "**/@adv/**".into(), "@ros2_lv/**".into()],
        ),
    ];
    let mut subjects = Vec::new();
    let mut policies = vec![];
    let mut everyone = Vec::new();
    for (n, who) in principals.iter().enumerate() {
        let own = principal_rules(n, who, cfg);
        let ids: Vec<Value> = own.iter().map(|r| r["id"].clone()).collect();
        rules.extend(own);
        let (user, cert) = (format!("{n}-user"), format!("{n}-cert"));
        subjects.push(json!({ "id": user, "usernames": [who.name] }));
        subjects.push(json!({ "id": cert, "cert_common_names": [who.name] }));
        everyone.extend([user.clone(), cert.clone()]);
        policies
            .push(json!({ "id": format!("{n}-scope"), "rules": ids, "subjects": [user, cert] }));
    }
    if !everyone.is_empty() {
        policies.push(json!({
            "id": "all",
            "rules": ["all-query", "all-reply", "all-learn-service"],
            "subjects": everyone,
        }));
    } else {
        rules.clear();
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

/// Whether a session config turns on its own access control.
pub fn has_own(session: &zenoh::Config) -> bool {
    session
        .get_json("access_control/enabled")
        .is_ok_and(|v| v == "true")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn principal(name: &str, role: Role, robots: &[&str]) -> Principal {
        Principal {
            name: name.into(),
            role,
            robots: robots.iter().map(|s| s.to_string()).collect(),
        }
    }

    fn keys_of(acl: &Value, id: &str) -> Vec<String> {
        acl["rules"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["id"] == id)
            .unwrap_or_else(|| panic!("no rule {id}"))["key_exprs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|k| k.as_str().unwrap().to_string())
            .collect()
    }

    #[test]
    fn a_robot_puts_only_its_own_keys_and_globs_become_sub_chunk_wildcards() {
        let cfg = ZenohConfig::default();
        let acl = access_control(
            &[
                principal("r1", Role::Robot, &["r1"]),
                principal("fleet", Role::Robot, &["fleet-*"]),
                principal("plan", Role::Planner, &[]),
            ],
            &cfg,
        );
        let puts = keys_of(&acl, "0-publishes");
        assert!(puts.contains(&"unrealnet/robots/r1/cloud".to_string()));
        assert!(puts.iter().all(|k| k.contains("r1")), "{puts:?}");
        let fleet = keys_of(&acl, "1-publishes");
        assert!(fleet.contains(&"unrealnet/robots/fleet-$*/cloud".to_string()));
        for k in puts.iter().chain(&fleet) {
            zenoh::key_expr::KeyExpr::new(k.clone()).unwrap_or_else(|e| panic!("{k}: {e}"));
        }
        // a planner never puts
        assert!(
            acl["rules"]
                .as_array()
                .unwrap()
                .iter()
                .all(|r| r["id"] != "2-publishes")
        );
        // the robot's user name and certificate name are its entry's name
        assert_eq!(acl["subjects"][0]["usernames"][0], "r1");
        assert_eq!(acl["subjects"][1]["cert_common_names"][0], "r1");
    }

    /// Whether any of `allowed` (key expressions) includes `key`.
    fn allows(allowed: &[String], key: &str) -> bool {
        let key = zenoh::key_expr::KeyExpr::new(key.to_string()).unwrap();
        allowed.iter().any(|a| {
            zenoh::key_expr::KeyExpr::new(a.clone())
                .unwrap()
                .includes(&key)
        })
    }

    #[test]
    fn a_robot_glob_that_matches_robots_does_not_reach_other_robots_keys() {
        let cfg = ZenohConfig::default();
        let acl = access_control(&[principal("r", Role::Robot, &["rob*"])], &cfg);
        let puts = keys_of(&acl, "0-publishes");
        assert!(!allows(&puts, "unrealnet/robots/other/cloud"), "{puts:?}");
        assert!(allows(&puts, "unrealnet/robots/robby/cloud"));
        let rmw = unrealnet_core::ros::rmw::data_key(
            0,
            "robby/points",
            &unrealnet_core::ros::rmw::POINT_CLOUD2,
        );
        assert!(allows(&puts, &rmw), "{rmw} not in {puts:?}");
        assert!(allows(&puts, "robby/points"));
        assert!(!allows(&puts, "other/points"));
    }

    #[test]
    fn the_default_ros_topics_belong_to_the_robot_that_covers_the_default_robot() {
        let cfg = ZenohConfig {
            ros_default_robot: "spot-01".into(),
            ..Default::default()
        };
        let acl = access_control(
            &[
                principal("spot", Role::Robot, &["spot-01"]),
                principal("other", Role::Robot, &["other"]),
            ],
            &cfg,
        );
        let rmw = unrealnet_core::ros::rmw::data_key(
            0,
            "points",
            &unrealnet_core::ros::rmw::POINT_CLOUD2,
        );
        assert!(allows(&keys_of(&acl, "0-publishes"), &rmw));
        assert!(!allows(&keys_of(&acl, "1-publishes"), &rmw));
    }
}
