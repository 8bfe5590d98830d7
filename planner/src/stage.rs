//! The planner's two stages: [`PolicyStage`] ([`Observation`] -> [`VelocityCommand`] through
//! [`PolicyNet`], optionally shielded by the LiDAR scan) and [`SafetyStage`] (command + LiDAR scan
//! -> [`SafeCommand`] through the [`SafetyGovernor`]). Both are built once and allocate nothing per
//! cycle.
//!
//! The governor's shield exists because a policy can deadlock under the governor: facing a person
//! its protective field touches, a greedy policy that asks to drive on along that arc gets no
//! forward speed every cycle, sees the same observation, and asks again until the episode times
//! out. With the governor's configuration as its shield, the policy stage picks the most probable
//! action whose arc the field leaves some forward speed (or that turns on the spot) whenever the
//! greedy one has none (shielded reinforcement learning's action masking, Alshiekh et al. 2018);
//! the governor still checks whatever comes out.
//!
//! Before that, the policy runs behind the clearance shield ([`crate::shield`]: the one its file
//! names, else the default): the stage picks the most probable action that keeps the robot clear
//! of what its observation's rays see, as in evaluation.
//!
//! The policy's 14 discrete actions are configuration: the caller passes in the table of the robot
//! the policy was trained for ([`crate::robot::action_table`]).

use sang_runtime::message::{LidarScan, Observation, SafeCommand, Stamped, VelocityCommand, MAX_BEAMS};
use sang_runtime::stage::{Cycle, Lifecycle, Stage, StageError};

use crate::observation::OBS_LEN;
use crate::policy::{LstmState, PolicyError, PolicyNet};
use crate::robot::N_ACTIONS;
use crate::safety::{self, ProtectiveField, SafetyConfig, SafetyGovernor, ScanInput};
use crate::shield::ClearanceShield;

/// Bit of [`VelocityCommand::flags`] set when a shield overrode the greedy action (the low 8 bits
/// hold the action index).
pub const CMD_FLAG_SHIELDED: u32 = 1 << 8;

/// Copies this cycle's scan into `dst`; false when it is missing, stale or flagged unusable.
fn load_scan(dst: &mut ScanInput, s: &Stamped<LidarScan>, k: u64) -> bool {
    if !s.header.current(k) {
        return false;
    }
    let r = s.payload.ranges();
    // Both scan capacities are 1081 beams; `ranges()` never exceeds it.
    let n = r.len().min(MAX_BEAMS);
    dst.ranges[..n].copy_from_slice(&r[..n]);
    dst.ranges[n..].fill(f32::INFINITY);
    dst.len = n as u16;
    dst.angle_min = s.payload.angle_min;
    dst.angle_increment = s.payload.angle_increment;
    dst.range_min = s.payload.range_min;
    true
}

/// What the policy stage reads.
#[derive(Debug, Clone, Copy, Default)]
pub struct PolicyInput {
    /// This cycle's observation.
    pub obs: Stamped<Observation>,
    /// This cycle's LiDAR scan (read only by the shield).
    pub scan: Stamped<LidarScan>,
}

/// Observation -> greedy action of the network (the greedy unblocked one, when shielded) -> that
/// action's `(v, w)`.
#[derive(Debug)]
pub struct PolicyStage {
    net: PolicyNet,
    state: LstmState,
    actions: [(f32, f32); N_ACTIONS],
    clearance: ClearanceShield,
    shield: Option<ProtectiveField>,
    scan: Box<ScanInput>,
    last_action: Option<usize>,
    shielded: u64,
    errors: u64,
}

impl PolicyStage {
    /// The stage with `net` and the `(v, w)` of each action index, behind its clearance shield
    /// ([`ClearanceShield::for_policy`]) and without the governor's shield. The LSTM state starts
    /// at zero.
    pub fn new(net: PolicyNet, actions: [(f32, f32); N_ACTIONS]) -> Self {
        Self {
            clearance: ClearanceShield::for_policy(net.metadata()),
            net,
            state: LstmState::default(),
            actions,
            shield: None,
            scan: Box::new(ScanInput::empty()),
            last_action: None,
            shielded: 0,
            errors: 0,
        }
    }
    /// Shields the policy with the governor's protective field: an action the field leaves no
    /// forward speed is not chosen while another is left ([`shielded_action`]); the clearance
    /// shield keeps no more than the field's radius ([`ClearanceShield::within_field`]).
    pub fn with_shield(mut self, governor: SafetyConfig) -> Self {
        self.clearance = self.clearance.within_field(governor.field_radius());
        self.shield = Some(ProtectiveField::new(governor));
        self
    }
    /// The clearance shield the policy runs behind.
    pub fn clearance(&self) -> ClearanceShield {
        self.clearance
    }
    /// Cycles on which a shield overrode the greedy action.
    pub fn shielded(&self) -> u64 {
        self.shielded
    }
    /// The action chosen last cycle.
    pub fn last_action(&self) -> Option<usize> {
        self.last_action
    }
    /// Cycles that produced no command.
    pub fn errors(&self) -> u64 {
        self.errors
    }
    /// The network.
    pub fn net(&self) -> &PolicyNet {
        &self.net
    }
}

impl Lifecycle for PolicyStage {
    /// Back to the start of an episode: the LSTM state zeroed, no action taken yet.
    fn reset(&mut self) {
        self.state.reset();
        self.last_action = None;
    }
}

impl Stage for PolicyStage {
    type Input = PolicyInput;
    type Output = Stamped<VelocityCommand>;

    fn name(&self) -> &'static str {
        "policy"
    }

    /// Writes the command with the chosen action index in `flags`. On a missing or bad observation the
    /// output is a FAULT-flagged zero command (the safety stage then stops) and the LSTM state is left
    /// as it was.
    fn process(
        &mut self,
        cycle: Cycle,
        input: &Self::Input,
        out: &mut Self::Output,
    ) -> Result<(), StageError> {
        let obs = &input.obs;
        out.payload = VelocityCommand::default();
        if !obs.header.current(cycle.k) {
            self.errors += 1;
            return Err(StageError::Unavailable("observation"));
        }
        if obs.payload.count as usize != OBS_LEN {
            self.errors += 1;
            return Err(StageError::BadInput("observation length"));
        }
        let r = self.net.act(obs.payload.as_slice(), &mut self.state);
        let act = match r {
            Ok(o) => o,
            Err(e) => {
                self.errors += 1;
                return Err(match e {
                    PolicyError::NonFiniteObservation { .. } => {
                        StageError::BadInput("non-finite observation")
                    }
                    _ => StageError::Fault("policy forward pass"),
                });
            }
        };
        let mut flags = 0;
        let greedy = self.clearance.choose(obs.payload.as_slice(), &act.logits, &self.actions, act.action);
        if greedy != act.action {
            flags |= CMD_FLAG_SHIELDED;
        }
        let act = match self.shield.as_mut() {
            Some(field) if load_scan(&mut self.scan, &input.scan, cycle.k) => {
                field.load(&self.scan);
                let a = shielded_action(field, &act.logits, &self.actions, greedy);
                if a != greedy {
                    flags |= CMD_FLAG_SHIELDED;
                }
                a
            }
            _ => greedy,
        };
        if flags & CMD_FLAG_SHIELDED != 0 {
            self.shielded += 1;
        }
        let Some(&(v, w)) = self.actions.get(act) else {
            self.errors += 1;
            return Err(StageError::Fault("action index outside the table"));
        };
        self.last_action = Some(act);
        out.header = cycle.header();
        out.header.t_source_ns = obs.header.t_source_ns;
        out.payload = VelocityCommand { v, w, flags: flags | act as u32, reserved: 0 };
        Ok(())
    }
}

/// The governor's shield: `greedy`, unless the governor's protective field (loaded with this
/// cycle's scan) leaves it no forward speed; then the action with the largest logit among those
/// it leaves some (or that do not drive forward), or `greedy` still when there is none.
pub fn shielded_action(
    field: &ProtectiveField,
    logits: &[f32; N_ACTIONS],
    actions: &[(f32, f32); N_ACTIONS],
    greedy: usize,
) -> usize {
    let blocked = |a: usize| actions.get(a).is_none_or(|&(v, w)| field.blocks(v, w));
    if !blocked(greedy) {
        return greedy;
    }
    (0..N_ACTIONS)
        .filter(|&a| !blocked(a))
        .fold(None, |best: Option<usize>, a| match best {
            Some(b) if logits[b] >= logits[a] => Some(b),
            _ => Some(a),
        })
        .unwrap_or(greedy)
}

/// What the safety stage reads.
#[derive(Debug, Clone, Copy, Default)]
pub struct SafetyInput {
    /// The policy's command of this cycle.
    pub cmd: Stamped<VelocityCommand>,
    /// This cycle's LiDAR scan.
    pub scan: Stamped<LidarScan>,
}

/// The safety governor on the stack's messages.
#[derive(Debug)]
pub struct SafetyStage {
    gov: SafetyGovernor,
    scan: Box<ScanInput>,
}

impl SafetyStage {
    /// The stage around `gov`.
    pub fn new(gov: SafetyGovernor) -> Self {
        Self { gov, scan: Box::new(ScanInput::empty()) }
    }
    /// The governor (counters, configuration).
    pub fn governor(&self) -> &SafetyGovernor {
        &self.gov
    }
}

impl Lifecycle for SafetyStage {
    /// The governor back at rest ([`SafetyGovernor::reset`]): its rate limits start from zero, not
    /// from the command before the stop.
    fn reset(&mut self) {
        self.gov.reset();
    }
}

impl Stage for SafetyStage {
    type Input = SafetyInput;
    type Output = Stamped<SafeCommand>;

    fn name(&self) -> &'static str {
        "safety"
    }

    /// Always produces a command (stopping when inputs are missing, stale or bad); the governor's
    /// `FLAG_*` bits say why it changed anything.
    fn process(
        &mut self,
        cycle: Cycle,
        input: &SafetyInput,
        out: &mut Self::Output,
    ) -> Result<(), StageError> {
        let c = &input.cmd;
        let cmd =
            c.header.current(cycle.k).then_some(safety::VelocityCommand { v: c.payload.v, w: c.payload.w });
        let scan = load_scan(&mut self.scan, &input.scan, cycle.k).then_some(&*self.scan);
        let o = self.gov.process(cmd, scan);
        out.header = cycle.header();
        out.header.t_source_ns = if cmd.is_some() { c.header.t_source_ns } else { cycle.t_ns };
        out.payload = SafeCommand { v: o.v, w: o.w, flags: o.flags, reserved: 0 };
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::PolicyArch;
    use crate::safety::{FLAG_NO_COMMAND, FLAG_NO_SCAN};
    use std::collections::BTreeMap;

    fn net() -> PolicyNet {
        let arch = PolicyArch::tiny(4);
        let mut seed = 1u32;
        let weights = arch
            .tensor_shapes()
            .iter()
            .map(|(_, s)| {
                (0..s.iter().product::<usize>())
                    .map(|_| {
                        seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                        (seed >> 8) as f32 / (1u32 << 24) as f32 - 0.5
                    })
                    .collect()
            })
            .collect();
        PolicyNet::new(arch, weights, BTreeMap::new()).unwrap()
    }

    #[test]
    fn behind_the_governor_the_clearance_shield_keeps_no_more_than_its_field() {
        let governor = SafetyConfig::default();
        let table = [(0.0f32, 0.0f32); N_ACTIONS];
        assert_eq!(
            PolicyStage::new(net(), table).clearance().clearance_m,
            ClearanceShield::DEFAULT.clearance_m
        );
        let st = PolicyStage::new(net(), table).with_shield(governor);
        assert!(governor.field_radius() < ClearanceShield::DEFAULT.clearance_m);
        assert_eq!(st.clearance().clearance_m, governor.field_radius());
        let narrow = ClearanceShield { clearance_m: 0.2, ..ClearanceShield::DEFAULT };
        assert_eq!(narrow.within_field(governor.field_radius()).clearance_m, 0.2);
        assert_eq!(narrow.within_field(f32::NAN).clearance_m, 0.2);
    }

    #[test]
    fn policy_maps_the_greedy_action_to_its_velocity_and_refuses_stale_input() {
        let table: [(f32, f32); N_ACTIONS] = core::array::from_fn(|i| (i as f32 * 0.1, -(i as f32)));
        let mut st = PolicyStage::new(net(), table);
        let mut input = PolicyInput { obs: observation(2), ..PolicyInput::default() };
        let mut out = Stamped::default();
        st.process(Cycle { k: 2, t_ns: 5 }, &input, &mut out).unwrap();
        let a = st.last_action().unwrap();
        assert_eq!((out.payload.v, out.payload.w, out.payload.flags), (table[a].0, table[a].1, a as u32));
        assert!(sang_runtime::stage::run(&mut st, Cycle { k: 3, t_ns: 6 }, &input, &mut out).is_err());
        assert!(!out.header.usable(), "a refused command goes out FAULT");
        input.obs.header.cycle = 4;
        input.obs.payload.values[7] = f32::NAN;
        assert_eq!(
            st.process(Cycle { k: 4, t_ns: 7 }, &input, &mut out),
            Err(StageError::BadInput("non-finite observation"))
        );
    }

    #[test]
    fn a_policy_whose_file_names_no_shield_runs_behind_the_default_clearance_shield() {
        let table: [(f32, f32); N_ACTIONS] = core::array::from_fn(|i| (i as f32 * 0.1, 0.0));
        let mut st = PolicyStage::new(net(), table);
        assert_eq!(st.clearance(), ClearanceShield::DEFAULT);
        // Someone 0.25 m away on every ray, closer than the shield allows: only standing still
        // (action 0, v = 0) gets no closer.
        let mut input = PolicyInput { obs: observation(2), ..PolicyInput::default() };
        input.obs.payload.values[crate::observation::N_RAYS..2 * crate::observation::N_RAYS].fill(0.025);
        let mut out = Stamped::default();
        st.process(Cycle { k: 2, t_ns: 5 }, &input, &mut out).unwrap();
        assert_eq!(st.last_action(), Some(0));
        assert_eq!(out.payload.v, 0.0);
    }

    fn observation(k: u64) -> Stamped<Observation> {
        let mut obs = Stamped::new(Cycle { k, t_ns: 5 }.header(), Observation::default());
        obs.payload.count = OBS_LEN as u32;
        obs.payload.values[..OBS_LEN].fill(0.5);
        obs
    }

    /// A 240-beam scan over the front with every return at `r` m.
    fn scan(k: u64, r: f32) -> Stamped<LidarScan> {
        let mut s = Stamped::new(Cycle { k, t_ns: 5 }.header(), LidarScan::default());
        s.payload.set_ranges(&[r; 240]);
        s.payload.angle_min = -1.2;
        s.payload.angle_increment = 0.01;
        s.payload.range_min = 0.05;
        s
    }

    #[test]
    fn the_shield_turns_a_blocked_policy_to_its_best_action_that_does_not_drive_forward() {
        // Which action the network prefers on this observation, and its logits.
        let obs = observation(0);
        let mut n = net();
        let logits = n.act(obs.payload.as_slice(), &mut LstmState::default()).unwrap().logits;
        let greedy = n.act(obs.payload.as_slice(), &mut LstmState::default()).unwrap().action;
        // The greedy action drives forward; two others turn on the spot or back up.
        let (a, b) = ((greedy + 3) % N_ACTIONS, (greedy + 7) % N_ACTIONS);
        let table: [(f32, f32); N_ACTIONS] = core::array::from_fn(|i| match i {
            i if i == a => (0.0, 1.0),
            i if i == b => (-0.1, -1.0),
            _ => (0.8, 0.0),
        });
        let best = if logits[a] >= logits[b] { a } else { b };
        let cfg = SafetyConfig::default();
        let mut st = PolicyStage::new(net(), table).with_shield(cfg);
        let mut out = Stamped::default();
        // Clear ahead: the greedy action, unflagged.
        let input = PolicyInput { obs: observation(0), scan: scan(0, 5.0) };
        st.process(Cycle { k: 0, t_ns: 5 }, &input, &mut out).unwrap();
        assert_eq!(out.payload.flags, greedy as u32);
        // Something within the field's margin all round (0.25 m from the centre): every forward
        // arc is blocked; the best action that does not drive forward.
        st.reset();
        let input = PolicyInput { obs: observation(1), scan: scan(1, 0.25) };
        st.process(Cycle { k: 1, t_ns: 5 }, &input, &mut out).unwrap();
        assert_eq!(out.payload.flags, CMD_FLAG_SHIELDED | best as u32);
        assert_eq!((out.payload.v, out.payload.w), table[best]);
        assert_eq!(st.shielded(), 1);
        // Near, but some forward speed fits: the governor will only slow it; no override.
        st.reset();
        let input = PolicyInput { obs: observation(2), scan: scan(2, 0.9) };
        st.process(Cycle { k: 2, t_ns: 5 }, &input, &mut out).unwrap();
        assert_eq!(out.payload.flags, greedy as u32);
        // No fresh scan: no shield (the governor stops without a scan anyway).
        st.reset();
        let input = PolicyInput { obs: observation(3), scan: scan(2, 0.25) };
        st.process(Cycle { k: 3, t_ns: 5 }, &input, &mut out).unwrap();
        assert_eq!(out.payload.flags, greedy as u32);
    }

    #[test]
    fn safety_stops_without_a_fresh_command_or_scan() {
        let mut st = SafetyStage::new(SafetyGovernor::new(SafetyConfig::default()).unwrap());
        let mut input = SafetyInput::default();
        let mut out = Stamped::default();
        st.process(Cycle { k: 0, t_ns: 0 }, &input, &mut out).unwrap();
        assert_eq!((out.payload.v, out.payload.w), (0.0, 0.0));
        assert_ne!(out.payload.flags & FLAG_NO_COMMAND, 0);
        assert_ne!(out.payload.flags & FLAG_NO_SCAN, 0);
        input.cmd =
            Stamped::new(Cycle { k: 1, t_ns: 0 }.header(), VelocityCommand { v: 0.5, ..Default::default() });
        input.scan.header = Cycle { k: 1, t_ns: 0 }.header();
        input.scan.payload.set_ranges(&[10.0; 240]);
        input.scan.payload.angle_increment = 0.01;
        st.process(Cycle { k: 1, t_ns: 0 }, &input, &mut out).unwrap();
        assert_eq!(out.payload.flags & (FLAG_NO_COMMAND | FLAG_NO_SCAN), 0);
        let dv = SafetyConfig::default().a_max * SafetyConfig::default().dt;
        assert!(out.payload.v > 0.0 && out.payload.v <= dv + 1e-6, "{:?}", out.payload);
    }
}
