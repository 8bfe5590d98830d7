//! What the people-stage tests share: a simulated episode seen by the default head camera, and the
//! people stage's input taken from it.

use sang_drivers::sensors::DepthCameraConfig;
use sang_drivers::sim::{CrowdSource, EnvConfig, WorldConfig};
use sang_drivers::stage::{SimOutput, SimSource};
use sang_perception::people::stage::PeopleInput;
use sang_planner::robot::PolicyKind;

/// A poster-session episode of synthetic crowds (generator seed 2023) with the default head camera.
pub fn camera_sim(seed: u64) -> SimSource {
    let cfg = EnvConfig::new(PolicyKind::Sang, WorldConfig::ps());
    SimSource::new(cfg, CrowdSource::synthetic(2023), seed)
        .unwrap()
        .with_depth_camera(DepthCameraConfig::default(), seed)
        .unwrap()
}

/// The people stage's input of the cycle `sim` just ran (its depth image and `out`'s scan).
pub fn people_input(sim: &SimSource, out: &SimOutput) -> Box<PeopleInput> {
    let mut input = PeopleInput::boxed();
    input.depth = *sim.depth().unwrap();
    input.scan = out.scan;
    input
}
