//! Toy stages and a toy pipeline shaped like the real cycle (scan -> people -> groups -> command ->
//! safe command), deterministic and allocation-free, for the executor and recorder tests.
#![allow(dead_code)]

use sang_runtime::executor::{CycleCtx, Pipeline, StageSpec};
use sang_runtime::message::{
    Groups, LidarScan, People, PersonMsg, SafeCommand, Stamped, VelocityCommand, MAX_BEAMS,
};
use sang_runtime::stage::{Cycle, Lifecycle, Stage, StageError};
use sang_runtime::topics::idx;

pub const STAGES: [StageSpec; 5] = [
    StageSpec { name: "scan", budget_ns: 5_000_000 },
    StageSpec { name: "people", budget_ns: 5_000_000 },
    StageSpec { name: "groups", budget_ns: 5_000_000 },
    StageSpec { name: "policy", budget_ns: 5_000_000 },
    StageSpec { name: "safety", budget_ns: 5_000_000 },
];

/// Pseudo-random scans from a seeded LCG; every 7th cycle has more beams than fit.
#[derive(Debug)]
pub struct ScanSource {
    state: u64,
    buf: [f32; MAX_BEAMS + 9],
}

impl ScanSource {
    pub fn new(seed: u64) -> Self {
        Self { state: seed, buf: [0.0; MAX_BEAMS + 9] }
    }
}

impl Lifecycle for ScanSource {
    /// Nothing: the scans are the world's, which goes on.
    fn reset(&mut self) {}
}

impl Stage for ScanSource {
    type Input = ();
    type Output = Stamped<LidarScan>;
    fn name(&self) -> &'static str {
        "scan"
    }
    fn process(&mut self, cycle: Cycle, _: &(), out: &mut Self::Output) -> Result<(), StageError> {
        let n = if cycle.k % 7 == 6 { MAX_BEAMS + 9 } else { 1000 + (cycle.k % 81) as usize };
        for r in &mut self.buf[..n] {
            self.state = self.state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            *r = 0.2 + ((self.state >> 40) as f32) / ((1u64 << 24) as f32) * 9.8;
        }
        out.header = cycle.header();
        out.payload.angle_min = -2.356;
        out.payload.angle_increment = 0.004363;
        out.payload.range_min = 0.05;
        out.payload.range_max = 10.0;
        let dropped = out.payload.set_ranges(&self.buf[..n]);
        out.header.add_dropped(dropped);
        Ok(())
    }
}

/// A person at every local minimum under 3 m.
#[derive(Debug, Default)]
pub struct PeopleFromScan;

impl Lifecycle for PeopleFromScan {
    fn reset(&mut self) {}
}

impl Stage for PeopleFromScan {
    type Input = Stamped<LidarScan>;
    type Output = Stamped<People>;
    fn name(&self) -> &'static str {
        "people"
    }
    fn process(
        &mut self,
        cycle: Cycle,
        scan: &Self::Input,
        out: &mut Self::Output,
    ) -> Result<(), StageError> {
        if !scan.header.usable() {
            return Err(StageError::Unavailable("scan"));
        }
        out.header = cycle.header();
        out.header.t_source_ns = scan.header.t_source_ns;
        out.payload.clear();
        let r = scan.payload.ranges();
        let mut dropped = 0;
        for i in 1..r.len().saturating_sub(1) {
            if r[i] < 3.0 && r[i] < r[i - 1] && r[i] < r[i + 1] {
                let a = scan.payload.angle_min + i as f32 * scan.payload.angle_increment;
                let p = PersonMsg {
                    id: i as u32,
                    flags: 0,
                    x: r[i] * a.cos(),
                    y: r[i] * a.sin(),
                    theta: a + core::f32::consts::PI,
                    theta_head: 0.0,
                };
                if !out.payload.push(p) {
                    dropped += 1;
                }
            }
        }
        out.header.add_dropped(dropped);
        Ok(())
    }
}

/// Chains people closer than 0.8 m into groups.
#[derive(Debug, Default)]
pub struct ToyGroups;

impl Lifecycle for ToyGroups {
    fn reset(&mut self) {}
}

impl Stage for ToyGroups {
    type Input = Stamped<People>;
    type Output = Stamped<Groups>;
    fn name(&self) -> &'static str {
        "groups"
    }
    fn process(
        &mut self,
        cycle: Cycle,
        people: &Self::Input,
        out: &mut Self::Output,
    ) -> Result<(), StageError> {
        if !people.header.usable() {
            return Err(StageError::Unavailable("people"));
        }
        let p = people.payload.as_slice();
        out.header = cycle.header();
        out.header.t_source_ns = people.header.t_source_ns;
        out.payload.labels = [0; 64];
        let mut g = 0;
        for i in 0..p.len() {
            if i > 0 {
                let (dx, dy) = (p[i].x - p[i - 1].x, p[i].y - p[i - 1].y);
                if dx * dx + dy * dy > 0.64 {
                    g += 1;
                }
            }
            out.payload.labels[i] = g;
        }
        out.payload.count = p.len() as u32;
        out.payload.n_groups = if p.is_empty() { 0 } else { g + 1 };
        Ok(())
    }
}

/// Slower with more groups.
#[derive(Debug, Default)]
pub struct ToyPolicy {
    w: f32,
}

impl Lifecycle for ToyPolicy {
    /// The smoothed turn rate starts again from zero.
    fn reset(&mut self) {
        self.w = 0.0;
    }
}

impl Stage for ToyPolicy {
    type Input = Stamped<Groups>;
    type Output = Stamped<VelocityCommand>;
    fn name(&self) -> &'static str {
        "policy"
    }
    fn process(
        &mut self,
        cycle: Cycle,
        groups: &Self::Input,
        out: &mut Self::Output,
    ) -> Result<(), StageError> {
        out.header = cycle.header();
        out.header.t_source_ns = groups.header.t_source_ns;
        if !groups.header.usable() {
            out.payload = VelocityCommand::default();
            return Err(StageError::Unavailable("groups"));
        }
        self.w = 0.9 * self.w + 0.01 * groups.payload.n_groups as f32;
        out.payload = VelocityCommand {
            v: 1.0 / (1.0 + groups.payload.n_groups as f32),
            w: self.w,
            flags: 0,
            reserved: 0,
        };
        Ok(())
    }
}

/// Clamps the command.
#[derive(Debug, Default)]
pub struct ToySafety;

impl Lifecycle for ToySafety {
    fn reset(&mut self) {}
}

impl Stage for ToySafety {
    type Input = Stamped<VelocityCommand>;
    type Output = Stamped<SafeCommand>;
    fn name(&self) -> &'static str {
        "safety"
    }
    fn process(&mut self, cycle: Cycle, cmd: &Self::Input, out: &mut Self::Output) -> Result<(), StageError> {
        out.header = cycle.header();
        out.header.t_source_ns = cmd.header.t_source_ns;
        let ok = cmd.header.usable();
        let (v, w) =
            if ok { (cmd.payload.v.clamp(-0.2, 0.5), cmd.payload.w.clamp(-1.0, 1.0)) } else { (0.0, 0.0) };
        out.payload = SafeCommand { v, w, flags: u32::from(!ok), reserved: 0 };
        Ok(())
    }
}

/// The toy cycle. With `feed` set, the scan source is skipped and the fed scan used (replay).
#[derive(Debug)]
pub struct ToyPipeline {
    pub source: ScanSource,
    pub people_stage: PeopleFromScan,
    pub groups_stage: ToyGroups,
    pub policy: ToyPolicy,
    pub safety: ToySafety,
    pub feed: Option<Stamped<LidarScan>>,
    pub scan: Stamped<LidarScan>,
    pub people: Stamped<People>,
    pub groups: Stamped<Groups>,
    pub cmd: Stamped<VelocityCommand>,
    pub safe: Stamped<SafeCommand>,
}

impl ToyPipeline {
    pub fn new(seed: u64) -> Box<Self> {
        Box::new(Self {
            source: ScanSource::new(seed),
            people_stage: PeopleFromScan,
            groups_stage: ToyGroups,
            policy: ToyPolicy::default(),
            safety: ToySafety,
            feed: None,
            scan: Stamped::default(),
            people: Stamped::default(),
            groups: Stamped::default(),
            cmd: Stamped::default(),
            safe: Stamped::default(),
        })
    }
}

impl Pipeline for ToyPipeline {
    fn run_cycle(&mut self, ctx: &mut CycleCtx<'_>) {
        match self.feed.take() {
            Some(scan) => {
                // Keep the stage statistics aligned: the source still "runs", on the fed data.
                self.scan = scan;
            }
            None => {
                // A failure shows as the scan's FAULT header, which the executor writes.
                let _ = ctx.stage(0, &mut self.source, &(), &mut self.scan);
            }
        }
        ctx.publish(idx::SCAN, &self.scan);
        let _ = ctx.stage(1, &mut self.people_stage, &self.scan, &mut self.people);
        ctx.publish(idx::PEOPLE, &self.people);
        let _ = ctx.stage(2, &mut self.groups_stage, &self.people, &mut self.groups);
        ctx.publish(idx::GROUPS, &self.groups);
        let _ = ctx.stage(3, &mut self.policy, &self.groups, &mut self.cmd);
        ctx.publish(idx::CMD_VEL, &self.cmd);
        let _ = ctx.stage(4, &mut self.safety, &self.cmd, &mut self.safe);
        ctx.publish(idx::SAFE_CMD, &self.safe);
    }
}
