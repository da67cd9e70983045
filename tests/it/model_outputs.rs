//! The shipped model's outputs on real scans are valid by construction
//! (model 2.0: the heads' parametrisation, `training/unrealnet_train/model.py`):
//! step >= 0, elevation = terrain + step, slopes in [0, pi/2], roughness >= 0,
//! stddev positive and finite, and the metadata's sigma calibration is applied.

use crate::it::common::real_data;
use unrealnet::core::feature_map::{FEATURE_COUNT, Feature};
use unrealnet::core::grid::GridSpec;
use unrealnet::io::read_cloud;
use unrealnet::model::onnx::Model;

fn shipped() -> Model {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/unrealnet-v1.onnx");
    Model::load(&path, &GridSpec::default(), 1).expect("the shipped model loads")
}

/// Counts of invalid values per feature of one prediction.
fn invalid_counts(mean: &[f32], stddev: &[f32], cells: usize) -> [usize; FEATURE_COUNT] {
    let layer = |f: Feature| &mean[f.index() * cells..(f.index() + 1) * cells];
    let mut bad = [0usize; FEATURE_COUNT];
    for f in Feature::ALL {
        let (m, s) = (
            layer(f),
            &stddev[f.index() * cells..(f.index() + 1) * cells],
        );
        for i in 0..cells {
            let v = m[i];
            let range_ok = match f {
                Feature::Step | Feature::LocalRough | Feature::Rough => v >= 0.0,
                Feature::LocalSlope | Feature::Slope => {
                    (0.0..=std::f32::consts::FRAC_PI_2).contains(&v)
                }
                Feature::Elevation => v >= layer(Feature::Terrain)[i],
                Feature::Terrain => true,
            };
            let ok = v.is_finite() && range_ok && s[i].is_finite() && s[i] > 0.0;
            bad[f.index()] += usize::from(!ok);
        }
    }
    bad
}

#[test]
fn real_frames_give_no_invalid_value() {
    let model = shipped();
    let heads = model
        .metadata()
        .extra
        .get("heads")
        .and_then(|h| h.get("version"))
        .and_then(|v| v.as_u64());
    assert_eq!(
        heads,
        Some(2),
        "the shipped model is not one with heads valid by construction"
    );
    let mut frames: Vec<(String, Vec<[f32; 3]>)> = (0..3)
        .map(|k| {
            let name = format!("ouster_os1_128_seq/frame{k}.bin");
            let cloud = read_cloud(&real_data(&name), None).unwrap();
            (name, cloud.into_xyz())
        })
        .collect();
    // the interior scan, and the Ouster frame lowered to legged-robot height
    // with its points scaled towards the sensor (a dense load on the grid)
    frames.push((
        "pcl_room_scan1.bin".into(),
        read_cloud(&real_data("pcl_room_scan1.bin"), None)
            .unwrap()
            .into_xyz(),
    ));
    let dense: Vec<[f32; 3]> = frames[0]
        .1
        .iter()
        .map(|p| [p[0] / 4.0, p[1] / 4.0, p[2] / 4.0])
        .collect();
    frames.push(("frame0 scaled by 1/4".into(), dense));
    let cells = model.pillar_spec().grid.cell_count();
    for (name, xyz) in &frames {
        let p = model.predict(xyz).unwrap();
        let sd = p.map.stddev().unwrap();
        let bad = invalid_counts(p.map.mean(), sd, cells);
        assert_eq!(
            bad, [0; FEATURE_COUNT],
            "{name}: invalid values per feature {bad:?}"
        );
    }
}

#[test]
fn the_shipped_model_carries_a_valid_sigma_calibration() {
    let model = shipped();
    let scales = model
        .metadata()
        .sigma_scale
        .as_ref()
        .expect("the shipped model has no sigma_scale");
    assert_eq!(scales.len(), FEATURE_COUNT);
    let factors = model.metadata().sigma_factors();
    assert!(
        factors.iter().all(|f| f.is_finite() && *f > 0.0),
        "{factors:?}"
    );
}

/// Issue 28: the shipped model's traversability calibration (an isotonic
/// map fitted on data/calib2, on `p` with the features comonotone) is
/// valid, and with `model.trav_calibration` on the service answers every
/// probability through it: a cost map of the real Ouster frame's prediction
/// is the map applied cell by cell to `min_f Φ_f`, the cost map with it off
/// is the paper's product, the calibration never raises a probability and
/// is no identity on these cells.
#[test]
fn with_trav_calibration_on_every_probability_goes_through_the_models_map() {
    use unrealnet::service::Service;
    use unrealnet::service::query::{
        Cells, Encoding, Limits, QueryParams, Source, TravQuery, UnknownPolicy,
    };
    let model = shipped();
    let cal = model
        .metadata()
        .trav_calibration()
        .unwrap()
        .expect("the shipped model has no trav_calibration");
    let cloud = read_cloud(&real_data("ouster_os1_128_seq/frame0.bin"), None).unwrap();
    let map = model.predict(cloud.xyz()).unwrap().map;
    let service = |on: bool| {
        let mut c: unrealnet::config::Config = (*crate::it::service::test_config(None)).clone();
        c.model.trav_calibration = on;
        Service::from_config(c.into_valid().unwrap()).unwrap()
    };
    let probabilities = |svc: &Service| {
        let q = TravQuery::new(
            Source::Inline(Box::new(map.clone())),
            QueryParams {
                limits: Some(Limits::Profile("spot".into())),
                encoding: Some(Encoding::Probability),
                // every cell the network predicts, not only those with points
                unknown: Some(UnknownPolicy::Inferred),
                ..QueryParams::default()
            },
        )
        .unwrap();
        match svc.traversability(&q).unwrap().cells {
            Cells::Probability(p) => p,
            other => panic!("{other:?}"),
        }
    };
    let (raw, calibrated) = (
        probabilities(&service(false)),
        probabilities(&service(true)),
    );
    use unrealnet::core::profile::RobotProfile;
    use unrealnet::core::traversability::{Dependence, probabilistic, probabilistic_with};
    assert_eq!(cal.dependence(), Dependence::Comonotone);
    assert!(cal.lowers_only());
    let spot = RobotProfile::preset("spot").unwrap();
    let product = probabilistic(&map, &spot).unwrap();
    let minimum = probabilistic_with(&map, &spot, Dependence::Comonotone).unwrap();
    let mut changed = 0;
    for (((r, c), prod), min) in raw.iter().zip(&calibrated).zip(&product).zip(&minimum) {
        if r.is_nan() {
            assert!(c.is_nan());
            continue;
        }
        assert_eq!(r, prod, "off: the paper's product");
        assert_eq!(*c, cal.apply(*min));
        assert!(*c <= *min + 1e-6, "the map raised {min} to {c}");
        changed += usize::from((c - min).abs() > 1e-3);
    }
    assert!(
        changed > 100,
        "the calibration changed only {changed} cells"
    );
}

/// What the probabilistic answers mean, as GetModelInfo and `GET /v1/model`
/// tell a planner: with the default config the shipped model's calibration
/// is applied and the features are comonotone; with `model.trav_calibration`
/// off, neither (the paper's product). Both doors say the same.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn model_info_says_whether_the_calibration_is_applied_and_its_dependence() {
    use crate::it::service::{client, test_config_with};
    use unrealnet::api::pb;
    for (on, dependence) in [(true, "comonotone"), (false, "independent")] {
        let r = unrealnet::server::start(test_config_with(None, |c| {
            c.model.trav_calibration = on;
        }))
        .await
        .unwrap();
        let info = client(&r)
            .await
            .get_model_info(pb::GetModelInfoRequest {})
            .await
            .unwrap()
            .into_inner();
        assert_eq!(info.trav_calibration_applied, on);
        assert_eq!(info.trav_dependence, dependence);
        let (code, _, body) =
            crate::it::auth::http(r.http_addr, "GET", "/v1/model", None, b"").await;
        assert_eq!(code, 200);
        assert_eq!(body["trav_calibration_applied"], on);
        assert_eq!(body["trav_dependence"], dependence);
        // the metadata is the model's either way
        assert_eq!(
            body["metadata"]["trav_calibration"]["dependence"],
            "comonotone"
        );
        r.shutdown().await;
    }
}
