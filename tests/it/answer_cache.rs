//! A fused-map query asked twice of the same map is answered once: the
//! second answer is the first (cells, sequence), counted as a cache hit; a
//! new scan, or any other parameter, is computed afresh.

use crate::it::service::{client, ingest, ouster_xyz, spot_nav2, test_config};
use unrealnet::api::pb;
use unrealnet::server;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_same_question_of_the_same_map_is_answered_once() {
    let r = server::start(test_config(None)).await.unwrap();
    let mut c = client(&r).await;
    let xyz = ouster_xyz();
    let hits = || r.service.metrics.cost_map_cache_hits.get();
    assert_eq!(ingest(&mut c, "a", xyz.clone(), 1, 0.0).await.sequence, 1);
    let planner = c.clone();
    let ask = |q: pb::TraversabilityRequest| {
        let mut c = planner.clone();
        async move { c.query_traversability(q).await.unwrap().into_inner() }
    };
    let first = ask(spot_nav2("a")).await;
    assert_eq!(hits(), 0);
    let again = ask(spot_nav2("a")).await;
    assert_eq!(hits(), 1, "the second identical query is a hit");
    assert_eq!((again.sequence, &again.nav2_cost), (1, &first.nav2_cost));
    assert!(
        again.age_ms >= first.age_ms,
        "the age runs on: {} < {}",
        again.age_ms,
        first.age_ms
    );
    // another risk is another question: computed, and its own answer
    let mut bolder = spot_nav2("a");
    bolder.risk_tolerance = 0.6;
    let b = ask(bolder).await;
    assert_eq!(hits(), 1);
    assert_ne!(
        b.nav2_cost, first.nav2_cost,
        "risk 0.6 marks fewer cells lethal than 0.2"
    );
    // a new scan moves the map: the answer is of sequence 2, never the kept one
    assert_eq!(ingest(&mut c, "a", xyz, 2, 1.0).await.sequence, 2);
    let after = ask(spot_nav2("a")).await;
    assert_eq!(hits(), 1, "a new map is no hit");
    assert_eq!(after.sequence, 2);
    assert_ne!(after.nav2_cost, first.nav2_cost);
    r.shutdown().await;
}
