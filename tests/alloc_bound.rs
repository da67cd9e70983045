//! The issue-18 acceptance check on allocation: the 24-byte
//! `QueryTraversability` that declares an 8192 x 8192 inline map is refused
//! without any single allocation over 10 MB, and quickly.
//!
//! Its own test binary with one test, so that a counting global allocator
//! sees only this server's allocations (the main integration binary runs
//! tests side by side).

use prost::Message;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};
use unrealnet::api::pb;

/// The system allocator, recording the largest single request.
struct Counting;

static LARGEST: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call is forwarded unchanged to the system allocator. (A
// global allocator cannot be written without `unsafe`: the workspace denies
// it, this one impl is allowed.)
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        // SAFETY: same layout, forwarded
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        // SAFETY: same layout, forwarded
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LARGEST.fetch_max(new_size, Ordering::Relaxed);
        // SAFETY: ptr was allocated by System with `layout`, forwarded
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: ptr was allocated by System with `layout`
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

fn tiny_huge_request() -> pb::TraversabilityRequest {
    pb::TraversabilityRequest {
        source: Some(pb::traversability_request::Source::InlineMap(
            pb::FeatureMap {
                grid: Some(pb::GridSpec {
                    cell_size_m: 0.05,
                    cells_per_side: 8192,
                    centre_x_m: 0.0,
                    centre_y_m: 0.0,
                }),
                layers: vec![],
                observed: vec![],
            },
        )),
        limits: Some(pb::RobotLimits {
            limits: Some(pb::robot_limits::Limits::Profile("spot".into())),
        }),
        ..Default::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_24_byte_inline_map_is_refused_fast_without_a_big_allocation() {
    let mut c = unrealnet::config::Config::default();
    c.server.http_addr = "127.0.0.1:0".into();
    c.server.grpc_addr = "127.0.0.1:0".into();
    c.model.path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/unrealnet-v1.onnx");
    c.zenoh.enabled = false;
    let r = unrealnet::server::start(c.into_valid().unwrap())
        .await
        .unwrap();
    let mut g = pb::unrealnet_client::UnrealnetClient::connect(format!("http://{}", r.grpc_addr))
        .await
        .unwrap();
    let req = tiny_huge_request();
    assert_eq!(req.encode_to_vec().len(), 24);
    // a first call warms the connection and the handlers up
    let _ = g.query_traversability(req.clone()).await;
    let mut took = Vec::new();
    for _ in 0..5 {
        LARGEST.store(0, Ordering::Relaxed);
        let t = Instant::now();
        let e = g.query_traversability(req.clone()).await.unwrap_err();
        took.push(t.elapsed());
        let largest = LARGEST.load(Ordering::Relaxed);
        assert_eq!(e.code(), tonic::Code::ResourceExhausted, "{e:?}");
        assert!(e.message().contains("limits.max_inline_map_cells"), "{e:?}");
        // the unguarded path asked for 7 x 8192² f32 (1.9 GB) at once
        assert!(
            largest < 10 << 20,
            "largest single allocation while refusing: {largest} bytes"
        );
    }
    took.sort();
    assert!(
        took[2] < Duration::from_millis(10),
        "median refusal took {:?} ({took:?})",
        took[2]
    );
    r.shutdown().await;
}
