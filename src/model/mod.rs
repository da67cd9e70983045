//! The learned model: UNRealNet exported to ONNX, run through ONNX Runtime
//! (`ort`, loaded at run time from a pinned library).
//!
//! * [`runtime`]: finds and loads the ONNX Runtime library once per process.
//! * [`metadata`]: the model's self-description and its checks against the
//!   service's grid and pillar input.
//! * [`onnx`]: the session: pillarise, run, unpack per-cell mean and stddev.

pub mod metadata;
pub mod onnx;
pub mod runtime;

pub use metadata::ModelMetadata;
pub use onnx::{Model, Prediction};
