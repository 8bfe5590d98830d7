//! The o-space detector's parameters every command that runs it accepts; unset flags take
//! `OspaceConfig::default()`. Under `--protocol lovo` the parameters are tuned per fold instead, and
//! `--stride-scale` restricts the search to one scale.

use clap::Args;
use sang_perception::features::Orientation;
use sang_perception::ospace::{OspaceConfig, StrideScale};

#[derive(Debug, Clone, Args, Default)]
pub struct OspaceArgs {
    /// O-space detector: distance from a person to the o-space centre they vote for, in metres
    /// (`--stride-scale metric`) or in the frame's median nearest-neighbour distances (`spacing`).
    #[arg(long)]
    pub ospace_stride: Option<f32>,
    /// O-space detector: what the stride, label cost and visibility radius are measured in
    /// (metric or spacing). Under `--protocol lovo`, the only scale the per-fold search tries.
    #[arg(long)]
    pub stride_scale: Option<StrideScale>,
    /// O-space detector: cost of one group, in squared units of --stride-scale (a vote farther than
    /// its square root from a group's centre stands alone).
    #[arg(long)]
    pub label_cost: Option<f32>,
    /// O-space detector: somebody within this distance of the segment from a person to a centre
    /// blocks that membership (units of --stride-scale; 0 turns visibility off).
    #[arg(long)]
    pub visibility: Option<f32>,
    /// O-space detector: orientation that places the vote (body, or head where measured).
    #[arg(long)]
    pub ospace_orientation: Option<Orientation>,
}

impl OspaceArgs {
    pub fn config(&self) -> OspaceConfig {
        let mut c = OspaceConfig::default();
        if let Some(d) = self.ospace_stride {
            c.stride = d;
        }
        if let Some(s) = self.stride_scale {
            c.scale = s;
        }
        if let Some(l) = self.label_cost {
            c.label_cost = l;
        }
        if let Some(v) = self.visibility {
            c.visibility = v;
        }
        if let Some(o) = self.ospace_orientation {
            c.orientation = o;
        }
        c
    }
}

/// The command-line flags that reproduce `c`.
pub fn ospace_flags_of(c: &OspaceConfig) -> String {
    format!(
        "--stride-scale {} --ospace-stride {} --label-cost {} --visibility {} --ospace-orientation {}",
        c.scale, c.stride, c.label_cost, c.visibility, c.orientation
    )
}
