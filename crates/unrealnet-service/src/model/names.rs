//! The names the exported graph and the service agree on: the model's
//! metadata key and the graph's input and output names (a leaf: the
//! metadata, the split and the session all read them).

/// `metadata_props` key holding the model's JSON self-description.
pub const METADATA_KEY: &str = "unrealnet";
/// Input and output names of the exported graph.
pub const INPUT_POINTS: &str = "points";
/// Cell index per point, int64.
pub const INPUT_CELL_INDEX: &str = "cell_index";
/// `[1, 7, N, N]` means.
pub const OUTPUT_MEAN: &str = "mean";
/// `[1, 7, N, N]` standard deviations.
pub const OUTPUT_STDDEV: &str = "stddev";
