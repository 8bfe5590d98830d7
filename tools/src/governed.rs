//! The onboard safety path inside the training and evaluation simulator: the robot's velocity goes
//! through the same [`SafetyGovernor`] (limits, acceleration bound, braking corridor) as in
//! `sang run`, fed a scan made from the environment's rays, and evaluation picks actions through the
//! same shield as the policy stage.
//!
//! Why: a policy trained on the bare simulator skims people at about 0.5 m, and onboard the governor
//! keeps slowing or stopping it there. Training governed (`sang train policy --governed`) lets the
//! policy learn the dynamics it will meet on the robot; evaluating governed (`sang eval nav
//! --governed`) measures what the onboard loop does, across many episodes.
//!
//! The scan: per ray, the nearer of the wall and person channels (people are discs of 0.25 m, so
//! a ray reads a person's surface, where the onboard LiDAR reads legs), over the 240 degrees in
//! front, one ray per degree; "nothing within range" is a no-return.

use anyhow::Context;
use sang_drivers::sim::Env;
use sang_planner::observation::{ray_angle, RAY_STEP_RAD};
use sang_planner::observation::{N_RAYS, RAY_RANGE_M};
use sang_planner::robot::{PolicyKind, Velocity, N_ACTIONS};
use sang_planner::safety::{ProtectiveField, SafetyGovernor, ScanInput, VelocityCommand};
use sang_planner::stage::shielded_action;

use sang_stack::robot::{actions_of, safety_config};

/// The governor (and shield) of one environment.
#[derive(Debug, Clone)]
pub struct Governed {
    gov: SafetyGovernor,
    field: ProtectiveField,
    actions: [(f32, f32); N_ACTIONS],
    scan: Box<ScanInput>,
}

impl Governed {
    /// The onboard configuration of `kind`'s robot ([`safety_config`]), at rest.
    pub fn new(kind: PolicyKind) -> anyhow::Result<Self> {
        let cfg = safety_config(kind);
        Ok(Self {
            gov: SafetyGovernor::new(cfg).context("safety configuration")?,
            field: ProtectiveField::new(cfg),
            actions: actions_of(kind),
            scan: Box::new(ScanInput::empty()),
        })
    }

    /// The radius of the governor's protective field (footprint plus sensing margin), m.
    pub fn field_radius(&self) -> f32 {
        self.gov.config().field_radius()
    }

    /// Back to rest, for a new episode.
    pub fn reset(&mut self) {
        self.gov.reset();
    }

    fn load_scan(&mut self, env: &Env) {
        let rays = env.scan();
        for i in 0..N_RAYS {
            let r = rays.obstacle[i].min(rays.people[i]);
            self.scan.ranges[i] = if r < RAY_RANGE_M { r } else { f32::INFINITY };
        }
        self.scan.ranges[N_RAYS..].fill(f32::INFINITY);
        self.scan.len = N_RAYS as u16;
        self.scan.angle_min = ray_angle(0);
        self.scan.angle_increment = RAY_STEP_RAD;
        self.scan.range_min = 0.0;
    }

    /// The command the robot executes this step when the policy asks for `cmd`.
    pub fn command(&mut self, env: &Env, cmd: Velocity) -> Velocity {
        self.load_scan(env);
        let out = self.gov.process(Some(VelocityCommand { v: cmd.v, w: cmd.w }), Some(&self.scan));
        Velocity { v: out.v, w: out.w }
    }

    /// Which actions the governor's field leaves some forward speed on the environment's current
    /// scan (turning on the spot and standing always): the mask training samples from, so that the
    /// action a governed policy learns from is one the governor lets it start.
    pub fn open_actions(&mut self, env: &Env) -> [bool; N_ACTIONS] {
        self.load_scan(env);
        self.field.load(&self.scan);
        core::array::from_fn(|a| !self.field.blocks(self.actions[a].0, self.actions[a].1))
    }

    /// The shield's choice ([`shielded_action`]) on the environment's current scan.
    pub fn shield(&mut self, env: &Env, logits: &[f32; N_ACTIONS], greedy: usize) -> usize {
        self.load_scan(env);
        self.field.load(&self.scan);
        shielded_action(&self.field, logits, &self.actions, greedy)
    }
}
