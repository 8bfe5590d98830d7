//! The people stage: a cycle's depth image and LiDAR scan -> the [`People`] message the groups stage
//! and the policy's observation read, in the robot's frame.
//!
//! In the camera's field of view people come from the depth image: the ONNX detector's boxes, each
//! placed on the floor at its robust box depth through the camera model ([`CameraModel::to_floor`]),
//! fragments of a person merged into it on the floor ([`super::place`]), and given the orientation
//! network's body orientation. The camera covers only its horizontal
//! field of view (58 degrees by default) while the LiDAR covers 240, so outside the camera's view the
//! model-free LiDAR leg detector ([`super::geometric`]) adds the people it finds; it cannot see which
//! way they face, so they carry [`PersonMsg::ORIENTATION_GUESSED`] and face the robot, as do the
//! camera's people beyond the orientation network's fixed batch (`ORIENT_BATCH`, counted). When the
//! detector fails in a cycle, the leg detector covers the camera's view too (counted).
//!
//! Allocation: none on the cycle thread. tract allocates its tensors per network run, so both
//! networks run on their own worker threads ([`super::worker`]; measured counts and bounds in
//! [`super::onnx`]); everything else is fixed-capacity. A worker that is late or dead fails the
//! camera's part of the cycle (counted in [`PeopleCounters::network_late`]) and the LiDAR serves.
//! Ids are per cycle (detection order); nothing is tracked across cycles.

use glam::Vec2;
use sang_runtime::message::{DepthImage, LidarScan, People, PersonMsg, Stamped};
use sang_runtime::stage::{Cycle, Lifecycle, Stage, StageError};

use super::geometric::{people_from_scan, LegDetectorConfig};
use super::onnx::{OnnxError, OrientationEstimate, OrientationEstimator, PersonDetector};
use super::place::{Placements, MIN_PERSON_SEPARATION_M};
use super::project::{CameraModel, Pose2};
use super::Detections;
use crate::scene::MAX_PEOPLE;

/// What the people stage reads each cycle. Large (a whole depth image): keep it boxed
/// ([`PeopleInput::boxed`]) and let the sensor source write into it.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PeopleInput {
    /// The depth image of this cycle.
    pub depth: Stamped<DepthImage>,
    /// The LiDAR scan of this cycle.
    pub scan: Stamped<LidarScan>,
}

// SAFETY: both fields are `Zeroable` messages, so the all-zero pattern is valid.
unsafe impl bytemuck::Zeroable for PeopleInput {}

impl PeopleInput {
    /// A zeroed input on the heap (never on the stack: it is over half a megabyte).
    pub fn boxed() -> Box<Self> {
        bytemuck::zeroed_box()
    }
}

/// The orientation given to a person at `p` whose facing is unknown: towards `viewer` (the robot).
pub fn facing_towards(p: Vec2, viewer: Vec2) -> f32 {
    (viewer.y - p.y).atan2(viewer.x - p.x)
}

/// Counters of the people stage.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PeopleCounters {
    /// Cycles run.
    pub cycles: u64,
    /// People found by the camera networks.
    pub from_camera: u64,
    /// People found by the LiDAR leg detector.
    pub from_lidar: u64,
    /// Detections left out because no valid depth lay in their box or the orientation failed.
    pub unplaced: u64,
    /// Detections merged on the floor into a better detection of the same person.
    pub merged: u64,
    /// Placed people beyond the orientation network's batch (`ORIENT_BATCH`), passed on facing the
    /// robot and flagged [`PersonMsg::ORIENTATION_GUESSED`].
    pub orientation_unestimated: u64,
    /// Cycles the depth image was missing, stale or unusable (the LiDAR alone served).
    pub depth_unavailable: u64,
    /// Cycles the detector or orientation network failed (the LiDAR alone served).
    pub network_errors: u64,
    /// Of those, cycles a network's worker thread timed out, was still busy with a late run, or had
    /// died.
    pub network_late: u64,
}

/// Depth image and scan -> people (see the module note).
#[derive(Debug)]
pub struct PeopleStage {
    camera: CameraModel,
    detector: PersonDetector,
    orientation: OrientationEstimator,
    legs: LegDetectorConfig,
    dets: Detections,
    /// This cycle's placed detections and their orientations.
    placements: Placements,
    estimates: [Option<OrientationEstimate>; MAX_PEOPLE],
    leg_points: [Vec2; MAX_PEOPLE],
    counters: PeopleCounters,
}

impl PeopleStage {
    /// The stage for a camera mounted as `camera` (its intrinsics must match the images it gets) and
    /// a LiDAR configured as `legs`.
    pub fn new(
        camera: CameraModel,
        detector: PersonDetector,
        orientation: OrientationEstimator,
        legs: LegDetectorConfig,
    ) -> Self {
        Self {
            camera,
            detector,
            orientation,
            legs,
            dets: Detections::default(),
            placements: Placements::default(),
            estimates: [None; MAX_PEOPLE],
            leg_points: [Vec2::ZERO; MAX_PEOPLE],
            counters: PeopleCounters::default(),
        }
    }
    /// Counters.
    pub fn counters(&self) -> PeopleCounters {
        self.counters
    }
    /// The camera model.
    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// Whether the robot-frame floor point `p` lies inside the camera's horizontal field of view.
    fn in_camera_view(&self, p: Vec2) -> bool {
        let o = self.camera.origin(Pose2::default()).truncate();
        let rel = p - o;
        let half_fov = (0.5 * self.camera.width as f32 / self.camera.fx).atan();
        rel.x > 0.0 && rel.y.atan2(rel.x).abs() <= half_fov
    }

    /// The detector.
    pub fn detector(&self) -> &PersonDetector {
        &self.detector
    }
    /// The orientation network.
    pub fn orientation(&self) -> &OrientationEstimator {
        &self.orientation
    }

    /// A network's error as the stage's, counting a late or dead worker.
    fn network_fault(&mut self, e: OnnxError, what: &'static str) -> StageError {
        if matches!(e, OnnxError::WorkerTimeout { .. } | OnnxError::WorkerBusy | OnnxError::WorkerDied) {
            self.counters.network_late += 1;
        }
        StageError::Fault(what)
    }

    /// The camera's people into `out`; `Err` when a network fails.
    fn camera_people(&mut self, depth: &DepthImage, out: &mut Stamped<People>) -> Result<(), StageError> {
        let (w, h) = (depth.width as usize, depth.height as usize);
        let pixels = &depth.depth_mm[..w * h];
        if let Err(e) = self.detector.detect(pixels, w, h, &mut self.dets) {
            return Err(self.network_fault(e, "person detector"));
        }
        let placed = &mut self.placements;
        placed.place(&self.camera, Pose2::default(), pixels, w, h, &self.dets, MIN_PERSON_SEPARATION_M);
        self.counters.unplaced += placed.unplaced as u64;
        self.counters.merged += placed.merged as u64;
        let n = placed.len();
        let estimated =
            match self.orientation.estimate_batch(pixels, w, h, placed.items(), &mut self.estimates[..n]) {
                Ok(estimated) => estimated,
                Err(e) => return Err(self.network_fault(e, "orientation")),
            };
        self.counters.orientation_unestimated += (n - estimated) as u64;
        for (k, (p, est)) in placed.floor().iter().zip(&self.estimates[..n]).enumerate() {
            let (flags, theta) = match est {
                Some(est) => (0, est.theta),
                // Beyond the orientation network's one batch: placed, facing unknown.
                None if k >= estimated => (PersonMsg::ORIENTATION_GUESSED, facing_towards(*p, Vec2::ZERO)),
                None => {
                    self.counters.unplaced += 1;
                    continue;
                }
            };
            let id = out.payload.count;
            if out.payload.push(PersonMsg { id, flags, x: p.x, y: p.y, theta, theta_head: 0.0 }) {
                self.counters.from_camera += 1;
            } else {
                out.header.add_dropped(1);
            }
        }
        Ok(())
    }

    /// LiDAR leg people into `out`: all of them when `everywhere`, else only those the camera
    /// cannot see.
    fn lidar_people(&mut self, scan: &LidarScan, everywhere: bool, out: &mut Stamped<People>) {
        let (n, dropped) = people_from_scan(scan, Pose2::default(), &self.legs, &mut self.leg_points);
        out.header.add_dropped(dropped);
        for k in 0..n {
            let p = self.leg_points[k];
            if !everywhere && self.in_camera_view(p) {
                continue;
            }
            let facing_robot = facing_towards(p, Vec2::ZERO);
            let id = out.payload.count;
            let m = PersonMsg {
                id,
                flags: PersonMsg::ORIENTATION_GUESSED,
                x: p.x,
                y: p.y,
                theta: facing_robot,
                theta_head: 0.0,
            };
            if out.payload.push(m) {
                self.counters.from_lidar += 1;
            } else {
                out.header.add_dropped(1);
            }
        }
    }

    fn depth_usable(&self, depth: &Stamped<DepthImage>, k: u64) -> bool {
        let img = &depth.payload;
        let matches = img.width as usize == self.camera.width
            && img.height as usize == self.camera.height
            && img.fx == self.camera.fx
            && img.fy == self.camera.fy
            && img.cx == self.camera.cx
            && img.cy == self.camera.cy;
        depth.header.current(k) && matches
    }
}

impl Lifecycle for PeopleStage {
    /// Nothing: each cycle's people come from that cycle's image and scan alone.
    fn reset(&mut self) {}
}

impl Stage for PeopleStage {
    type Input = PeopleInput;
    type Output = Stamped<People>;

    fn name(&self) -> &'static str {
        "people"
    }

    fn process(
        &mut self,
        cycle: Cycle,
        input: &Self::Input,
        out: &mut Self::Output,
    ) -> Result<(), StageError> {
        self.counters.cycles += 1;
        out.payload.clear();
        let scan_ok = input.scan.header.current(cycle.k);
        let depth_ok = self.depth_usable(&input.depth, cycle.k);
        if !scan_ok && !depth_ok {
            return Err(StageError::Unavailable("depth image and scan"));
        }
        out.header = cycle.header();
        out.header.t_source_ns =
            if depth_ok { input.depth.header.t_source_ns } else { input.scan.header.t_source_ns };
        let mut camera_ok = false;
        if !depth_ok {
            self.counters.depth_unavailable += 1;
        } else if self.camera_people(&input.depth.payload, out).is_ok() {
            camera_ok = true;
        } else {
            self.counters.network_errors += 1;
            out.payload.clear();
        }
        if scan_ok {
            self.lidar_people(&input.scan.payload, !camera_ok, out);
        }
        Ok(())
    }
}
