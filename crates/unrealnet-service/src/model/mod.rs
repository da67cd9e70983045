//! The learned model: UNRealNet exported to ONNX, run through ONNX Runtime
//! (`ort`, loaded at run time from a pinned library).
//!
//! * [`runtime`]: finds and loads the ONNX Runtime library once per process.
//! * [`metadata`]: the model's self-description and its checks against the
//!   service's grid and pillar input.
//! * [`onnx`]: the session: pillarise, PointNet + pool in Rust, run the
//!   rest of the network, unpack per-cell mean and stddev.
//! * [`split`], [`onnx_file`]: where the graph is cut (the model's metadata
//!   `split`, checked against the graph) and the cut itself.

pub mod metadata;
pub mod names;
pub mod onnx;
pub mod onnx_file;
pub mod runtime;
pub mod split;

pub use metadata::ModelMetadata;
pub use onnx::{Model, OrtSettings, Prediction, ReferenceGraph};
