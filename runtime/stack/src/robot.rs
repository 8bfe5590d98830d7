//! The robot's configuration as the stack assembles it: the built-in scenarios, the group detector
//! and people source of a run, the policy file, the safety governor's and the route's settings for
//! the simulated robot, and the networks built into the binary. Training and evaluation (in
//! `sang-tools`) use the same governor and route settings from here, so what a policy is trained
//! against is what the robot runs.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use sang_drivers::sensors::DepthCameraConfig;
use sang_drivers::sim::{WorldConfig, PASSAGE_CELL_M};
use sang_perception::ahc::AhcConfig;
use sang_perception::growl::GrowlModel;
use sang_perception::people::geometric::LegDetectorConfig;
use sang_perception::people::onnx::{OrientationEstimator, PersonDetector};
use sang_perception::people::stage::PeopleStage;
use sang_perception::stage::GroupDetector;
use sang_planner::observation::HUMAN_RADIUS_M;
use sang_planner::policy::PolicyNet;
use sang_planner::robot::{action_table, PolicyKind, RobotLimits, N_ACTIONS};
use sang_planner::route::RouteConfig;
use sang_planner::safety::{RobotSafetySpec, SafetyConfig};

use crate::config::Models;

/// The repository's copy of the shipped SANG policy, where a build from this tree finds it (a path
/// into the build tree: on a robot it is not there, and [`resolve_policy`] looks elsewhere first).
pub const DEFAULT_POLICY: &str =
    concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/sang-synthetic.safetensors");

/// The shipped SANG policy's file name (beside the binary in `models/`, and in the repository).
pub const SHIPPED_POLICY_FILE: &str = "sang-synthetic.safetensors";
/// The path [`load_policy`] reads as the copy of the shipped policy built into the binary (what
/// [`resolve_policy`] falls back to, and what a recording of such a run names).
pub const BUILT_IN_POLICY: &str = "built-in:sang-synthetic.safetensors";
/// The shipped policy, built into the binary so that it runs wherever it is copied.
const SHIPPED_POLICY: &[u8] = include_bytes!("../../../models/sang-synthetic.safetensors");

/// The shipped GROWL (one member) and iGROWL (5-fold ensemble) detectors, trained by `sang train
/// growl` on 60 % of SALSA-PS (seed 0; derived from SALSA, CC BY-NC-SA 3.0: see their metadata and
/// the README). Built into the binary so that it runs wherever it is copied.
const SHIPPED_GROWL: &[u8] = include_bytes!("../../../models/growl-salsa-ps.safetensors");
const SHIPPED_IGROWL: &[u8] = include_bytes!("../../../models/igrowl-salsa-ps.safetensors");
/// The shipped person detector, trained by `sang train detector` (see `models/README.md`).
pub const SHIPPED_DETECTOR: &[u8] = include_bytes!("../../../models/detector-synthetic.onnx");
/// The shipped orientation network, trained by `sang train orientation`.
pub const SHIPPED_ORIENTATION: &[u8] = include_bytes!("../../../models/orientation-synthetic.onnx");

/// The shipped model for `ensemble` (false: GROWL, true: iGROWL).
pub fn shipped_growl(ensemble: bool) -> anyhow::Result<GrowlModel> {
    let bytes = if ensemble { SHIPPED_IGROWL } else { SHIPPED_GROWL };
    GrowlModel::from_safetensors_bytes(bytes).context("the shipped GROWL model does not load")
}

/// The people stage with the shipped networks and the default camera and LiDAR leg detector.
pub fn people_stage() -> anyhow::Result<PeopleStage> {
    people_stage_with(&Models::default())
}

/// The people stage with `models`' networks (the shipped ones where a file is not named).
pub fn people_stage_with(models: &Models) -> anyhow::Result<PeopleStage> {
    let read =
        |p: &Option<PathBuf>, shipped: &'static [u8]| -> anyhow::Result<std::borrow::Cow<'static, [u8]>> {
            Ok(match p {
                Some(p) => std::fs::read(p).with_context(|| format!("reading {}", p.display()))?.into(),
                None => shipped.into(),
            })
        };
    let which =
        |p: &Option<PathBuf>| p.as_ref().map_or_else(|| "the built-in".into(), |p| p.display().to_string());
    let detector = PersonDetector::from_bytes(&read(&models.detector, SHIPPED_DETECTOR)?)
        .with_context(|| format!("loading {} person detector", which(&models.detector)))?;
    let orientation = OrientationEstimator::from_bytes(&read(&models.orientation, SHIPPED_ORIENTATION)?)
        .with_context(|| format!("loading {} orientation network", which(&models.orientation)))?;
    Ok(PeopleStage::new(
        DepthCameraConfig::default().camera,
        detector,
        orientation,
        LegDetectorConfig::default(),
    ))
}

/// Which networks `models` names, for the run's start-up message.
pub fn describe_models(models: &Models) -> String {
    let which =
        |p: &Option<PathBuf>| p.as_ref().map_or_else(|| "built in".into(), |p| p.display().to_string());
    format!("person detector {}, orientation network {}", which(&models.detector), which(&models.orientation))
}

/// The group detector of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GroupsMethod {
    /// Agglomerative clustering (tuned configuration).
    Ahc,
    /// The shipped GROWL (one member).
    Growl,
    /// The shipped iGROWL (5-member ensemble).
    Igrowl,
}

impl GroupsMethod {
    /// Every method.
    pub const ALL: [Self; 3] = [Self::Ahc, Self::Growl, Self::Igrowl];

    /// Name in recordings, reports and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ahc => "ahc",
            Self::Growl => "growl",
            Self::Igrowl => "igrowl",
        }
    }

    /// Parses [`GroupsMethod::name`].
    pub fn parse(s: &str) -> Result<Self, crate::Error> {
        Self::ALL.into_iter().find(|m| m.name() == s).ok_or_else(|| crate::Error::UnknownName {
            what: "groups method",
            name: s.to_owned(),
            choices: "ahc, growl, igrowl",
        })
    }

    /// The detector (the GROWL weights are read here, and only here).
    pub fn detector(self) -> anyhow::Result<GroupDetector> {
        Ok(match self {
            Self::Ahc => GroupDetector::ahc(AhcConfig::default()).context("AHC configuration")?,
            Self::Growl => GroupDetector::growl(&shipped_growl(false)?),
            Self::Igrowl => GroupDetector::growl(&shipped_growl(true)?),
        })
    }
}

/// A built-in scenario: a hall around a synthetic reception crowd.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scenario {
    /// Name (`--scenario`).
    pub name: &'static str,
    /// How the hall is built around the crowd.
    pub world: WorldConfig,
    /// Seed of the crowd generator (the episode seed picks the scene).
    pub generator_seed: u64,
}

/// The scenarios `sang run --scenario` knows.
pub const SCENARIOS: [Scenario; 2] = [
    Scenario { name: "synthetic", world: WorldConfig::ps(), generator_seed: 2023 },
    Scenario { name: "synthetic-cpp", world: WorldConfig::cpp(), generator_seed: 2023 },
];

/// The scenario `name`.
pub fn scenario(name: &str) -> anyhow::Result<Scenario> {
    SCENARIOS.iter().copied().find(|s| s.name == name).with_context(|| {
        let names: Vec<_> = SCENARIOS.iter().map(|s| s.name).collect();
        format!("unknown scenario {name:?}; built in: {}", names.join(", "))
    })
}

/// A loaded policy and where it came from.
#[derive(Debug, Clone)]
pub struct LoadedPolicy {
    /// The network.
    pub net: PolicyNet,
    /// The file it was read from.
    pub path: PathBuf,
    /// FNV-1a of the file's bytes (recorded, checked on replay).
    pub fnv: u64,
}

/// FNV-1a 64 of `bytes`.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Reads the policy at `path` (safetensors written by `sang train policy`); [`BUILT_IN_POLICY`] is
/// the copy of the shipped policy built into the binary.
pub fn load_policy(path: &Path) -> anyhow::Result<LoadedPolicy> {
    if path == Path::new(BUILT_IN_POLICY) {
        let net =
            PolicyNet::from_safetensors_bytes(SHIPPED_POLICY).context("the built-in policy does not load")?;
        return Ok(LoadedPolicy { net, path: path.to_path_buf(), fnv: fnv1a(SHIPPED_POLICY) });
    }
    if !path.exists() {
        bail!(
            "SANG policy {} not found (pass --policy FILE, a file written by `sang train policy`)",
            path.display()
        );
    }
    let bytes = std::fs::read(path).with_context(|| format!("reading policy {}", path.display()))?;
    let net = PolicyNet::from_safetensors_bytes(&bytes)
        .with_context(|| format!("loading policy {}", path.display()))?;
    Ok(LoadedPolicy { net, path: path.to_path_buf(), fnv: fnv1a(&bytes) })
}

/// The policy file of a run, resolved at run time: the one `named` (a flag or the robot
/// configuration, which must exist), else the shipped policy as a file, looked for in `models/`
/// beside the binary, `../models/` beside it (an installed tree) and the repository this binary was
/// built from ([`DEFAULT_POLICY`]), else the copy built into the binary ([`BUILT_IN_POLICY`]).
/// Returns the path [`load_policy`] reads and why that one, for the run's start-up message.
pub fn resolve_policy(named: Option<(&Path, &str)>) -> (PathBuf, String) {
    if let Some((p, by)) = named {
        return (p.to_path_buf(), format!("named by {by}"));
    }
    let beside = std::env::current_exe().ok().and_then(|e| e.parent().map(Path::to_path_buf));
    let candidates = beside
        .iter()
        .flat_map(|d| [d.join("models"), d.join("../models")])
        .map(|d| d.join(SHIPPED_POLICY_FILE))
        .chain([PathBuf::from(DEFAULT_POLICY)]);
    let mut looked = Vec::new();
    for c in candidates {
        if c.is_file() {
            return (c, "the shipped policy".into());
        }
        looked.push(c.display().to_string());
    }
    (
        PathBuf::from(BUILT_IN_POLICY),
        format!("the copy built into the binary: no {SHIPPED_POLICY_FILE} in {}", looked.join(", ")),
    )
}

/// The policy kind a network is for: SANG reads four ray channels (with group labels), Do et al. three.
pub fn policy_kind(net: &PolicyNet) -> PolicyKind {
    if net.arch().channels == 4 {
        PolicyKind::Sang
    } else {
        PolicyKind::Do2019
    }
}

/// The `(v, w)` of each of `kind`'s 14 actions, as the planner's stages and shields take them.
pub fn actions_of(kind: PolicyKind) -> [(f32, f32); N_ACTIONS] {
    let t = action_table(kind);
    core::array::from_fn(|i| (t[i].v, t[i].w))
}

/// The governor for `kind`'s robot: [`SafetyConfig::for_robot`] on the simulated robot
/// ([`RobotSafetySpec::SIMULATED`]) with `kind`'s footprint and turn limits and the governor's
/// own cap of 1 m/s forward. `v_min = 0`: the simulated LiDAR covers the 240 degrees in front and
/// the field only the path ahead, so nothing watches behind the robot and a reverse command
/// (SANG's action 13) becomes a stop rather than a blind drive into whatever is there (with
/// reverse allowed, an untrained policy backed into the hall's wall within seconds). The robot is
/// round, so a blocked arc stops its forward motion but lets it turn on the spot: with both
/// stopped, a policy that kept asking to drive on stood still until the episode's time limit.
/// The policy stage is shielded with this configuration (it picks an arc the field leaves open).
pub fn safety_config(kind: PolicyKind) -> SafetyConfig {
    let l = RobotLimits::of(kind);
    SafetyConfig::for_robot(&RobotSafetySpec {
        v_max: l.v_max.min(1.0),
        w_max: l.w_max,
        footprint_radius_m: l.radius,
        ..RobotSafetySpec::SIMULATED
    })
}

/// The centre distance from everyone that a governed robot must keep to pass a standing person:
/// the governor's field radius (footprint plus margin, [`safety_config`]) plus a body's radius.
/// The governor never moves the footprint within its margin of a return it sees, so a gap
/// narrower than this cannot be crossed under the governor unless people step aside.
pub fn governed_clearance_m(kind: PolicyKind) -> f32 {
    safety_config(kind).field_radius() + HUMAN_RADIUS_M
}

/// How far the grid of [`sang_drivers::sim::passage`] may underestimate a passage: half a cell's
/// diagonal.
pub const PASSAGE_TOLERANCE_M: f64 = 0.5 * std::f64::consts::SQRT_2 * PASSAGE_CELL_M as f64;

/// [`governed_clearance_m`] as the bound compares it: a crowd whose free passage is narrower
/// (less the grid's tolerance) cannot be crossed under the governor unless people step aside.
pub fn governed_passage_m(kind: PolicyKind) -> f64 {
    f64::from(governed_clearance_m(kind))
}

/// The route the governed stack heads along ([`sang_planner::route`]): the shortest way to
/// the goal that keeps [`governed_clearance_m`] from everyone, so that what the policy is steered
/// through is what the governor lets it pass.
///
/// For a policy that sees groups (SANG) the route is group-aware: a cell inside a group's o-space
/// costs [`ROUTE_OSPACE_STEPS`] cells more while a way keeps the full clearance
/// ([`RouteConfig::ospace_steps`]), so the robot is steered round conversations where it can be,
/// and where no way keeps the clearance it does not wait inside one: after
/// [`ROUTE_LINGER_STEPS`] without progress there it is led out ([`RouteConfig::linger_steps`]).
/// Do et al. sees no groups and keeps the plain route.
pub fn governed_route(kind: PolicyKind) -> RouteConfig {
    let plain = RouteConfig::governed(governed_clearance_m(kind), RobotLimits::of(kind).radius);
    if !kind.sees_group_labels() {
        return plain;
    }
    RouteConfig { ospace_steps: ROUTE_OSPACE_STEPS, linger_steps: ROUTE_LINGER_STEPS, ..plain }
}

/// The group-aware route's extra cost of an o-space cell, in straight cell steps. Chosen on
/// evaluation seed 7 (300 CPP episodes: breaches 7.76 with the plain route, 6.61 / 6.14 / 6.38 /
/// 6.52 at 2 / 4 / 8 / 16) and measured on seeds 0-2 (docs/navigation.md, "A group-aware route").
pub const ROUTE_OSPACE_STEPS: f32 = 4.0;

/// Steps (3 s) a robot may stand or circle inside an o-space without coming closer to the goal,
/// where no way keeps the governor's clearance, before the route leads it out
/// ([`RouteConfig::linger_steps`]). Chosen beforehand as three replanning periods, long enough to
/// cross a pair's o-space at the governed crawl; 20 gave the same on synthetic CPP seed 1
/// (docs/navigation.md, "Leaving a conversation it lingers in").
pub const ROUTE_LINGER_STEPS: u32 = 30;

/// Seed of the simulated camera's noise in an episode seeded `seed`.
pub fn camera_seed(seed: u64) -> u64 {
    seed ^ 0xca3e_5eed
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_built_in_policy_is_the_shipped_file_and_is_the_last_resort() {
        let built_in = load_policy(Path::new(BUILT_IN_POLICY)).unwrap();
        let file = load_policy(Path::new(DEFAULT_POLICY)).unwrap();
        assert_eq!(built_in.fnv, file.fnv);
        // In this repository the shipped file is found, and named as such.
        let (path, why) = resolve_policy(None);
        assert_eq!((path.as_path(), why.as_str()), (Path::new(DEFAULT_POLICY), "the shipped policy"));
        let (path, why) = resolve_policy(Some((Path::new("p.safetensors"), "--policy")));
        assert_eq!((path, why.as_str()), (PathBuf::from("p.safetensors"), "named by --policy"));
        let e = load_policy(Path::new("no/such.safetensors")).unwrap_err().to_string();
        assert!(e.contains("no/such.safetensors not found"), "{e}");
    }
}
