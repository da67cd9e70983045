//! Where the service cuts the model: its metadata's `split` names the pooled
//! grid tensor and the PointNet's initializers; this module checks those
//! names against the graph and builds the two halves, the Rust
//! [`PointNet`] and the ONNX graph from the grid on.
//!
//! The metadata is written by `python -m unrealnet_train.export` (or added
//! to an older export with `--annotate-split MODEL`). A model without it, or
//! whose names do not describe `ScatterElements(max)` of
//! `Gemm(Div(points, input_scale), weight, bias)`, is refused naming what
//! does not fit.

use crate::core::pillar::PILLAR_FEATURES;
use crate::core::pointnet::{POINTNET_CHANNELS, PointNet};
use crate::error::{Error, Result};
use crate::model::names::{INPUT_POINTS, METADATA_KEY};
use crate::model::onnx_file::{self, Graph, Node};
use serde::{Deserialize, Serialize};

/// The only `split.version` this build reads.
pub const SPLIT_VERSION: u32 = 1;

/// The pooled grid tensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplitGrid {
    /// Its name in the graph (the ScatterElements output).
    pub tensor: String,
    /// `[cells, channels]`.
    pub shape: [usize; 2],
}

/// Names of the PointNet's initializers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplitPointNet {
    /// `[inputs]` divisors of the pillar values.
    pub input_scale: String,
    /// `[inputs, channels]`.
    pub weight: String,
    /// `[channels]`.
    pub bias: String,
    /// Values per point (8).
    pub inputs: usize,
    /// Output channels (32).
    pub channels: usize,
}

/// Metadata `split`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplitMeta {
    /// Must be [`SPLIT_VERSION`].
    pub version: u32,
    /// The cut.
    pub grid: SplitGrid,
    /// The part before it.
    pub pointnet: SplitPointNet,
}

/// The model cut in two.
#[derive(Debug)]
pub struct Split {
    /// The first layer, run in Rust.
    pub pointnet: PointNet,
    /// The ONNX file of the graph from the grid on (input `grid_input`).
    pub unet_model: Vec<u8>,
    /// Name of that graph's input.
    pub grid_input: String,
}

fn bad(source: &str, field: &str, expected: String) -> Error {
    Error::format(
        source,
        format!("metadata_props[{METADATA_KEY}].split.{field}"),
        expected,
    )
}

/// Checks `meta` against the model file `model` (`cells` grid cells) and
/// cuts it.
pub fn split(model: &[u8], meta: Option<&SplitMeta>, cells: usize, source: &str) -> Result<Split> {
    let Some(meta) = meta else {
        return Err(Error::format(
            source,
            format!("metadata_props[{METADATA_KEY}].split"),
            "the PointNet split of the graph (export with unrealnet_train.export, or add it with \
             `python -m unrealnet_train.export --annotate-split MODEL`)",
        ));
    };
    check_sizes(meta, cells, source)?;
    let graph_err = |e: onnx_file::Problem| Error::format(source, "the ONNX graph", e);
    let graph = onnx_file::graph(model).map_err(graph_err)?;
    check_structure(&graph, meta, source)?;
    let floats = |field: &str, name: &str, dims: &[i64]| -> Result<Vec<f32>> {
        let init = graph.initializer(name).ok_or_else(|| {
            bad(
                source,
                &format!("pointnet.{field}"),
                format!("an initializer `{name}` in the graph"),
            )
        })?;
        if init.dims != dims {
            return Err(bad(
                source,
                &format!("pointnet.{field}"),
                format!("`{name}` of shape {dims:?}, the graph's is {:?}", init.dims),
            ));
        }
        init.floats().ok_or_else(|| {
            bad(
                source,
                &format!("pointnet.{field}"),
                format!("`{name}` to hold float32 values"),
            )
        })
    };
    let (i, c) = (PILLAR_FEATURES as i64, POINTNET_CHANNELS as i64);
    let p = &meta.pointnet;
    let pointnet = PointNet::new(
        &floats("input_scale", &p.input_scale, &[i])?,
        &floats("weight", &p.weight, &[i, c])?,
        &floats("bias", &p.bias, &[c])?,
    )
    .map_err(|e| bad(source, "pointnet", format!("usable weights ({e})")))?;
    let shape = [meta.grid.shape[0] as i64, meta.grid.shape[1] as i64];
    let unet_model = onnx_file::cut_at(model, &meta.grid.tensor, &shape)
        .map_err(|e| bad(source, "grid.tensor", e))?;
    Ok(Split {
        pointnet,
        unet_model,
        grid_input: meta.grid.tensor.clone(),
    })
}

fn check_sizes(meta: &SplitMeta, cells: usize, source: &str) -> Result<()> {
    if meta.version != SPLIT_VERSION {
        return Err(bad(
            source,
            "version",
            format!("{SPLIT_VERSION}, got {}", meta.version),
        ));
    }
    let p = &meta.pointnet;
    if p.inputs != PILLAR_FEATURES || p.channels != POINTNET_CHANNELS {
        return Err(bad(
            source,
            "pointnet",
            format!(
                "{PILLAR_FEATURES} inputs and {POINTNET_CHANNELS} channels (the PointNet this build runs), got {} and {}",
                p.inputs, p.channels
            ),
        ));
    }
    if meta.grid.shape != [cells, POINTNET_CHANNELS] {
        return Err(bad(
            source,
            "grid.shape",
            format!(
                "[{cells}, {POINTNET_CHANNELS}] (the model's grid), got {:?}",
                meta.grid.shape
            ),
        ));
    }
    Ok(())
}

/// The named tensors must be `ScatterElements(max)` of
/// `Gemm(Div(points, input_scale), weight, bias)`.
fn check_structure(graph: &Graph<'_>, meta: &SplitMeta, source: &str) -> Result<()> {
    let p = &meta.pointnet;
    let pool = graph
        .producer(&meta.grid.tensor)
        .filter(|n| {
            n.op_type == "ScatterElements"
                && n.attribute("reduction").and_then(|a| a.s.as_deref()) == Some(b"max")
        })
        .ok_or_else(|| {
            bad(
                source,
                "grid.tensor",
                format!(
                    "`{}` to be made by ScatterElements(reduction = max)",
                    meta.grid.tensor
                ),
            )
        })?;
    let gemm = pool
        .inputs
        .get(2)
        .and_then(|t| graph.producer(t))
        .filter(|n| is_plain_gemm(n, &p.weight, &p.bias))
        .ok_or_else(|| {
            bad(
                source,
                "pointnet",
                format!(
                    "the pool's values from Gemm(x, `{}`, `{}`) with alpha = beta = 1 and no transposes",
                    p.weight, p.bias
                ),
            )
        })?;
    let div_ok = gemm
        .inputs
        .first()
        .and_then(|t| graph.producer(t))
        .is_some_and(|n| {
            n.op_type == "Div"
                && n.inputs.first().map(String::as_str) == Some(INPUT_POINTS)
                && n.inputs.get(1) == Some(&p.input_scale)
        });
    if !div_ok {
        return Err(bad(
            source,
            "pointnet.input_scale",
            format!(
                "the Gemm's input to be Div({INPUT_POINTS}, `{}`)",
                p.input_scale
            ),
        ));
    }
    Ok(())
}

fn is_plain_gemm(n: &Node<'_>, weight: &str, bias: &str) -> bool {
    let int = |name: &str| n.attribute(name).and_then(|a| a.i).unwrap_or(0);
    let float = |name: &str| n.attribute(name).and_then(|a| a.f).unwrap_or(1.0);
    n.op_type == "Gemm"
        && n.inputs.get(1).map(String::as_str) == Some(weight)
        && n.inputs.get(2).map(String::as_str) == Some(bias)
        && int("transA") == 0
        && int("transB") == 0
        && float("alpha") == 1.0
        && float("beta") == 1.0
}
