//! The AHC choices every command that runs AHC accepts; unset flags take `AhcConfig::default()`.

use clap::Args;
use sang_perception::ahc::{AhcConfig, Linkage, Selection};
use sang_perception::features::{Orientation, TopDownFeatures};

#[derive(Debug, Clone, Args, Default)]
pub struct AhcArgs {
    /// Linkage: average, centroid, complete, median, single, ward, weighted.
    #[arg(long)]
    pub linkage: Option<Linkage>,
    /// Number of groups: ch (Calinski-Harabasz, highest), db (Davies-Bouldin, lowest) or cut=D.
    #[arg(long)]
    pub select: Option<Selection>,
    /// Features clustered: pos (x, y), ospace (o-space centre a stride ahead of each body), both.
    #[arg(long)]
    pub features: Option<TopDownFeatures>,
    /// Person-to-o-space-centre distance in metres (ospace and both features).
    #[arg(long)]
    pub stride: Option<f64>,
    /// Min-max normalise every feature over the frame's people (true or false).
    #[arg(long)]
    pub normalise: Option<bool>,
    /// Orientation that places the o-space centre: body or head (head falls back to body).
    #[arg(long)]
    pub orientation: Option<Orientation>,
    /// Start from the thesis-faithful configuration (average linkage, CH, positions) instead of the
    /// tuned default; other flags still apply on top.
    #[arg(long)]
    pub thesis: bool,
}

impl AhcArgs {
    pub fn config(&self) -> AhcConfig {
        let mut c = if self.thesis { AhcConfig::thesis() } else { AhcConfig::default() };
        if let Some(l) = self.linkage {
            c.linkage = l;
        }
        if let Some(s) = self.select {
            c.selection = s;
        }
        if let Some(f) = self.features {
            c.features = f;
        }
        if let Some(d) = self.stride {
            c.stride = d;
        }
        if let Some(n) = self.normalise {
            c.normalise = n;
        }
        if let Some(o) = self.orientation {
            c.orientation = o;
        }
        c
    }
}

/// The command-line flags that reproduce `c`.
pub fn flags_of(c: &AhcConfig) -> String {
    let mut s = format!(
        "--linkage {} --select {} --features {} --normalise {}",
        c.linkage, c.selection, c.features, c.normalise
    );
    if c.features != TopDownFeatures::Position {
        s.push_str(&format!(" --stride {} --orientation {}", c.stride, c.orientation));
    }
    s
}
