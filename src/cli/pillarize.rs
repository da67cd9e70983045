//! `unrealnet pillarize`: writes the network's input for one cloud, so the
//! Python training code can check it computes the same tensors.

use crate::core::pillar::{PILLAR_FEATURES, PillarSpec, PillarWork};
use crate::error::Error;
use crate::io::{CloudFormat, read_cloud};
use clap::Args;
use safetensors::{Dtype, tensor::TensorView};
use std::path::PathBuf;

/// Arguments of `unrealnet pillarize`.
#[derive(Debug, Args)]
pub struct PillarizeArgs {
    /// The cloud, taken as already gravity-aligned (frame G).
    #[arg(long)]
    pub cloud: PathBuf,
    /// Format, when the extension does not tell.
    #[arg(long)]
    pub format: Option<CloudFormat>,
    /// Output safetensors file: `features` F32 [N, 8], `cell_index` I64 [N].
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `unrealnet pillarize`.
pub fn run(a: &PillarizeArgs) -> anyhow::Result<()> {
    let cloud = read_cloud(&a.cloud, a.format)?;
    let spec = PillarSpec::default();
    let p = spec.pillarize(cloud.xyz(), &mut PillarWork::default());
    let n = p.cell_index.len();
    let feats: Vec<u8> = p
        .features
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let cells: Vec<u8> = p.cell_index.iter().flat_map(|v| v.to_le_bytes()).collect();
    let bad =
        |e: safetensors::SafeTensorError| Error::invalid("out", format!("cannot serialise: {e}"));
    let views = vec![
        (
            "features".to_string(),
            TensorView::new(Dtype::F32, vec![n, PILLAR_FEATURES], &feats).map_err(bad)?,
        ),
        (
            "cell_index".to_string(),
            TensorView::new(Dtype::I64, vec![n], &cells).map_err(bad)?,
        ),
    ];
    let bytes = safetensors::serialize(views, None).map_err(bad)?;
    std::fs::write(&a.out, bytes).map_err(|e| Error::io(&a.out, e))?;
    eprintln!(
        "{n} points kept ({} outside the grid, {} outside the height range, {} non-finite) -> {}",
        p.outside_grid,
        p.outside_height_range,
        p.non_finite,
        a.out.display()
    );
    Ok(())
}
