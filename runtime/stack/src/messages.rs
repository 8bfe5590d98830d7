//! The messages of one cycle and what each stage does with them: [`Messages`] holds one slot per
//! topic (and each stage's input buffer), [`Messages::run`] runs one stage on them, and the topic
//! dispatch (topic index to message and payload type) is written once, in [`carried_topics!`].
//!
//! The in-process [`crate::Stack`] runs every stage through the executor; a node
//! ([`crate::node`]) runs its one stage alone, after putting its inputs in place with
//! [`Messages::set_bytes`]. Both go through [`Messages::run`], so a stage sees the same input in
//! both.

use sang_drivers::can::master::{STOP_BUS_OFF, STOP_DRIVE_FAULT, STOP_HEARTBEAT_LOST};
use sang_drivers::stage::{BaseInput, SimBaseOutput, SimOutput};
use sang_perception::people::stage::{PeopleInput, PeopleStage};
use sang_perception::stage::GroupsStage;
use sang_planner::observe::{ObserveInput, ObserveStage};
use sang_planner::stage::{PolicyInput, PolicyStage, SafetyInput, SafetyStage};
use sang_runtime::executor::CycleCtx;
use sang_runtime::message::{
    status, BaseState, DepthImage, EpisodeStatus, Groups, Header, LidarScan, Observation, Payload, People,
    PlantMotion, SafeCommand, SizeMismatch, Stamped, VelocityCommand, WatchdogStatus,
};
use sang_runtime::stage::{Cycle, Lifecycle, Stage, StageError};
use sang_runtime::topics::idx;
use sang_runtime::watchdog::{StageHealth, Watchdog, WatchdogInput};

use crate::graph::{stage, PeopleSource, CYCLE, N_WATCHED, WATCHED};
use crate::stack::Source;

/// What runs a stage: the executor (timed, with every stage's health) or nothing (a node, which
/// has its stage alone).
pub trait Runner {
    /// The cycle being run.
    fn cycle(&self) -> Cycle;
    /// Runs `stage` (index `id`) on `input` into `output`.
    fn run<S: Stage + ?Sized>(
        &mut self,
        id: usize,
        stage: &mut S,
        input: &S::Input,
        output: &mut S::Output,
    ) -> Result<(), StageError>;
    /// Stage `id`'s health as an executor beside it saw it; `None` without one.
    fn health(&self, id: usize) -> Option<StageHealth>;
}

impl Runner for CycleCtx<'_> {
    fn cycle(&self) -> Cycle {
        CycleCtx::cycle(self)
    }
    fn run<S: Stage + ?Sized>(
        &mut self,
        id: usize,
        stage: &mut S,
        input: &S::Input,
        output: &mut S::Output,
    ) -> Result<(), StageError> {
        self.stage(id, stage, input, output)
    }
    fn health(&self, id: usize) -> Option<StageHealth> {
        Some(CycleCtx::health(self, id))
    }
}

/// A stage run on its own in cycle `0` (a node: no executor, no other stage beside it).
#[derive(Debug, Clone, Copy)]
pub struct Alone(pub Cycle);

impl Runner for Alone {
    fn cycle(&self) -> Cycle {
        self.0
    }
    fn run<S: Stage + ?Sized>(
        &mut self,
        _: usize,
        stage: &mut S,
        input: &S::Input,
        output: &mut S::Output,
    ) -> Result<(), StageError> {
        sang_runtime::stage::run(stage, self.0, input, output)
    }
    fn health(&self, _: usize) -> Option<StageHealth> {
        None
    }
}

/// One stage of the cycle, borrowed to run it ([`Messages::run`]).
#[derive(Debug)]
pub enum StageMut<'a> {
    /// [`stage::SOURCE`].
    Source(&'a mut Source),
    /// [`stage::PEOPLE`].
    People(&'a mut PeopleStage),
    /// [`stage::GROUPS`].
    Groups(&'a mut GroupsStage),
    /// [`stage::OBSERVE`].
    Observe(&'a mut ObserveStage),
    /// [`stage::POLICY`].
    Policy(&'a mut PolicyStage),
    /// [`stage::SAFETY`].
    Safety(&'a mut SafetyStage),
    /// [`stage::WATCHDOG`].
    Watchdog(&'a mut Watchdog),
    /// [`stage::BASE`].
    Base(&'a mut crate::base::RobotBase),
}

impl<'a> StageMut<'a> {
    /// What happens to the stage between cycles.
    pub fn lifecycle(self) -> &'a mut dyn Lifecycle {
        match self {
            Self::Source(s) => s.lifecycle(),
            Self::People(s) => s,
            Self::Groups(s) => s,
            Self::Observe(s) => s,
            Self::Policy(s) => s,
            Self::Safety(s) => s,
            Self::Watchdog(s) => s,
            Self::Base(s) => s,
        }
    }
    /// The stage's index in [`CYCLE`].
    pub fn id(&self) -> usize {
        match self {
            Self::Source(_) => stage::SOURCE,
            Self::People(_) => stage::PEOPLE,
            Self::Groups(_) => stage::GROUPS,
            Self::Observe(_) => stage::OBSERVE,
            Self::Policy(_) => stage::POLICY,
            Self::Safety(_) => stage::SAFETY,
            Self::Watchdog(_) => stage::WATCHDOG,
            Self::Base(_) => stage::BASE,
        }
    }
}

/// Makes a payload-typed value for a topic ([`with_payload`]): the one place where a topic index
/// becomes its payload type (iceoryx2 ports, for one).
pub trait PayloadVisitor {
    /// What the visitor makes.
    type Output;
    /// Makes it for payload `T`.
    fn visit<T: Payload>(self) -> Self::Output;
}

/// The messages of a cycle: the last message on every topic the stack carries, and each stage's
/// input buffer. Nothing here allocates after construction.
#[derive(Debug)]
pub struct Messages {
    people_source: PeopleSource,
    /// The source's output of the last cycle (scan, ground-truth people, episode status, and the
    /// simulator's truth, which is no topic).
    pub sim: SimOutput,
    /// The people stage's input (this cycle's depth image and scan).
    people_in: Box<PeopleInput>,
    /// The people of the last cycle (the people stage's, or the source's ground truth).
    pub people: Stamped<People>,
    /// Groups of the last cycle.
    pub groups_msg: Stamped<Groups>,
    observe_in: ObserveInput,
    /// Observation of the last cycle.
    pub obs: Stamped<Observation>,
    policy_in: Box<PolicyInput>,
    /// The policy's command of the last cycle.
    pub cmd: Stamped<VelocityCommand>,
    safety_in: SafetyInput,
    /// The governor's command of the last cycle.
    pub safe: Stamped<SafeCommand>,
    wd_in: WatchdogInput,
    /// The watchdog's status of the last cycle.
    pub wd: Stamped<WatchdogStatus>,
    base_in: BaseInput,
    /// The base's report of the last cycle.
    pub base_out: SimBaseOutput,
    /// Last cycle each watched stage's output was usable (the watchdog's view without an executor).
    seen_ok: [Option<u64>; N_WATCHED],
}

/// The topic dispatch, written once: each carried topic with its payload type and its slot in
/// [`Messages`]. Generates [`Messages::bytes`], [`Messages::set_bytes`], [`Messages::header`],
/// [`Messages::publish`] and [`with_payload`].
macro_rules! carried_topics {
    ($($topic:ident: $ty:ty => $($slot:ident).+;)*) => {
        impl Messages {
            /// The bytes of the message on topic `t` (an index into [`sang_runtime::topics::ALL`]).
            pub fn bytes(&self, t: usize) -> Option<&[u8]> {
                match t {
                    $(idx::$topic => Some(self.$($slot).+.as_bytes()),)*
                    _ => None,
                }
            }
            /// Overwrites the message on topic `t` with `bytes` (exactly its size).
            pub fn set_bytes(&mut self, t: usize, bytes: &[u8]) -> Result<(), SizeMismatch> {
                match t {
                    $(idx::$topic => self.$($slot).+.copy_from_bytes(bytes),)*
                    _ => Err(SizeMismatch { expected: 0, got: bytes.len() }),
                }
            }
            /// The header of the message on topic `t`.
            pub fn header(&self, t: usize) -> Option<Header> {
                match t {
                    $(idx::$topic => Some(self.$($slot).+.header),)*
                    _ => None,
                }
            }
            /// Publishes the message on topic `t` through the executor (nothing for a topic the
            /// stack does not carry).
            pub fn publish(&self, t: usize, ctx: &mut CycleCtx<'_>) {
                match t {
                    $(idx::$topic => ctx.publish(t, &self.$($slot).+),)*
                    _ => {}
                }
            }
        }

        /// `v` made for the payload type of topic `t`; `None` for a topic the stack does not carry.
        pub fn with_payload<V: PayloadVisitor>(t: usize, v: V) -> Option<V::Output> {
            match t {
                $(idx::$topic => Some(v.visit::<$ty>()),)*
                _ => None,
            }
        }
    };
}

carried_topics! {
    SCAN: LidarScan => sim.scan;
    DEPTH: DepthImage => people_in.depth;
    PEOPLE: People => people;
    EPISODE: EpisodeStatus => sim.episode;
    GROUPS: Groups => groups_msg;
    OBSERVATION: Observation => obs;
    CMD_VEL: VelocityCommand => cmd;
    SAFE_CMD: SafeCommand => safe;
    WATCHDOG: WatchdogStatus => wd;
    BASE_STATE: BaseState => base_out.state;
    PLANT_MOTION: PlantMotion => base_out.motion;
}

impl Messages {
    /// Empty messages of a stack whose people come from `people`.
    pub fn new(people: PeopleSource) -> Self {
        Self {
            people_source: people,
            sim: SimOutput::default(),
            people_in: PeopleInput::boxed(),
            people: Stamped::default(),
            groups_msg: Stamped::default(),
            observe_in: ObserveInput::default(),
            obs: Stamped::default(),
            policy_in: Box::default(),
            cmd: Stamped::default(),
            safety_in: SafetyInput::default(),
            safe: Stamped::default(),
            wd_in: WatchdogInput::default(),
            wd: Stamped::default(),
            base_in: BaseInput::default(),
            base_out: SimBaseOutput::default(),
            seen_ok: [None; N_WATCHED],
        }
    }

    /// Where the people come from.
    pub fn people_source(&self) -> PeopleSource {
        self.people_source
    }

    /// The depth image the people stage reads (the source's of this cycle, with camera people).
    pub fn depth_mut(&mut self) -> &mut Stamped<DepthImage> {
        &mut self.people_in.depth
    }

    /// Runs `stage` on these messages for `r`'s cycle. `watch_overruns`:
    /// the watchdog takes the executor's deadline overruns as faults (see
    /// [`crate::Stack::watch_overruns`]). Errors show as FAULT headers in the outputs, which the
    /// next stage refuses; the caller counts them (the executor does).
    pub fn run(
        &mut self,
        stage: StageMut<'_>,
        r: &mut impl Runner,
        watch_overruns: bool,
    ) -> Result<(), StageError> {
        match stage {
            StageMut::Source(source) => {
                let motion = self.base_out.motion;
                let result = match &mut *source {
                    Source::Sim(s) => r.run(stage::SOURCE, &mut **s, &motion, &mut self.sim),
                    Source::Replay(s) => r.run(stage::SOURCE, s, &(), &mut self.sim),
                };
                match self.people_source {
                    PeopleSource::Camera => {
                        if let Some(d) = source.depth() {
                            self.people_in.depth.header = d.header;
                            self.people_in.depth.payload = d.payload;
                        }
                    }
                    PeopleSource::GroundTruth => self.people = self.sim.people,
                }
                result
            }
            StageMut::People(p) => {
                self.people_in.scan = self.sim.scan;
                r.run(stage::PEOPLE, p, &*self.people_in, &mut self.people)
            }
            StageMut::Groups(g) => r.run(stage::GROUPS, g, &self.people, &mut self.groups_msg),
            StageMut::Observe(o) => {
                self.observe_in.people = self.people;
                self.observe_in.groups = self.groups_msg;
                self.observe_in.base = self.base_out.state;
                r.run(stage::OBSERVE, o, &self.observe_in, &mut self.obs)
            }
            StageMut::Policy(p) => {
                self.policy_in.obs = self.obs;
                self.policy_in.scan = self.sim.scan;
                r.run(stage::POLICY, p, &*self.policy_in, &mut self.cmd)
            }
            StageMut::Safety(s) => {
                self.safety_in.cmd = self.cmd;
                self.safety_in.scan = self.sim.scan;
                r.run(stage::SAFETY, s, &self.safety_in, &mut self.safe)
            }
            StageMut::Watchdog(w) => {
                let k = r.cycle().k;
                self.fill_watchdog_input(k);
                for (slot, &s) in WATCHED.iter().enumerate() {
                    self.wd_in.stages[slot] = match r.health(s) {
                        Some(mut h) => {
                            h.overran &= watch_overruns;
                            h
                        }
                        None => self.health_from_output(slot, s, k),
                    };
                }
                r.run(stage::WATCHDOG, w, &self.wd_in, &mut self.wd)
            }
            StageMut::Base(b) => {
                self.base_in.safe = self.safe;
                self.base_in.watchdog = self.wd;
                r.run(stage::BASE, b, &self.base_in, &mut self.base_out)
            }
        }
    }

    /// The base's input as the node that runs the CANopen master takes it.
    pub fn base_input(&self) -> BaseInput {
        BaseInput { safe: self.safe, watchdog: self.wd }
    }

    /// Everything but stage health in the watchdog's input for cycle `k`: sensor and people headers,
    /// the drive state the base reported last cycle, and the governor's verdict on this cycle's
    /// command.
    fn fill_watchdog_input(&mut self, k: u64) {
        let i = &mut self.wd_in;
        i.sensor = self.sim.scan.header;
        i.people = self.people.header;
        let stop = self.base_out.state.payload.stop_flags;
        i.drive_heartbeat_lost = stop & STOP_HEARTBEAT_LOST != 0;
        i.drive_fault = stop & STOP_DRIVE_FAULT != 0;
        i.bus_off = stop & STOP_BUS_OFF != 0;
        i.command_rejected = self.safe.header.cycle == k
            && self.safe.payload.flags & sang_planner::safety::FLAG_NON_FINITE != 0;
        i.stage_count = N_WATCHED;
    }

    /// Watched stage `s`'s health (slot `slot`) judged from its first output, for a watchdog with
    /// no executor beside it (a node): the last cycle that output was usable, and a FAULT header as
    /// an error (what the in-process executor's health says for a stage that completes or fails a
    /// cycle).
    fn health_from_output(&mut self, slot: usize, s: usize, k: u64) -> StageHealth {
        let h = CYCLE[s].outputs.first().and_then(|o| self.header(o.topic)).unwrap_or_default();
        if h.usable() {
            self.seen_ok[slot] = Some(self.seen_ok[slot].map_or(h.cycle, |c| c.max(h.cycle)));
        }
        // Stages after the watchdog publish last cycle's output by now, the others this cycle's:
        // an output older than that missed its consumers' input deadline, which is the
        // multi-process stack's deadline overrun.
        let due = if s > stage::WATCHDOG { k.saturating_sub(1) } else { k };
        StageHealth {
            last_cycle: self.seen_ok[slot],
            overran: h.cycle < due,
            errored: h.has(status::FAULT) && h.cycle + 1 >= k,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sang_runtime::topics::ALL;

    struct Size;
    impl PayloadVisitor for Size {
        type Output = (&'static str, usize);
        fn visit<T: Payload>(self) -> Self::Output {
            (T::SCHEMA, Stamped::<T>::SIZE)
        }
    }

    #[test]
    fn every_published_topic_has_a_slot_of_its_own_type() {
        let mut m = Messages::new(PeopleSource::Camera);
        for t in crate::graph::CAMERA_PUBLISH_ORDER {
            let (schema, size) = with_payload(t, Size).expect("carried");
            assert_eq!((schema, size), (ALL[t].schema, ALL[t].size), "{}", ALL[t].name);
            let mut bytes = m.bytes(t).expect("slot").to_vec();
            assert_eq!(bytes.len(), size);
            bytes[..8].copy_from_slice(&(t as u64 + 5).to_le_bytes());
            m.set_bytes(t, &bytes).unwrap();
            assert_eq!(m.header(t).map(|h| h.cycle), Some(t as u64 + 5));
            assert!(m.set_bytes(t, &bytes[1..]).is_err());
        }
        assert!(m.bytes(idx::CLOCK).is_none() && with_payload(idx::CLOCK, Size).is_none());
    }
}
