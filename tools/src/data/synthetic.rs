//! The built-in synthetic crowds of `sang-drivers` as a [`Dataset`].
// Interface placeholder while the generator is written in the same change; replaced before commit.
use super::Dataset;

pub fn load(seed: u64, frames: usize) -> anyhow::Result<Dataset> {
    anyhow::bail!("synthetic generator not built yet (seed {seed}, {frames} frames)")
}
