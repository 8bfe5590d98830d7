//! The cycle, declared once: [`CYCLE`] lists the stages in the order they run, each with its
//! inputs (this cycle's or the previous one's), its outputs and its deadline. Everything else about
//! the graph derives from the table, at compile time where it can: the stage indices ([`stage`]),
//! the publish orders ([`PUBLISH_ORDER`], [`CAMERA_PUBLISH_ORDER`]), the watchdog's watched stages
//! ([`WATCHED`]), each node's depth in a multi-process cycle ([`depth`]), the producer of every topic
//! ([`producer`]), the node names ([`NODE_STAGES`]) and the executor's deadlines ([`stage_specs`]).
//! `const` assertions below refuse a table whose order does not work (an input read in this cycle
//! before its producer runs, a topic produced twice). Adding a stage is one entry here plus the
//! stage's code in [`crate::messages`] and [`crate::stack`].
//!
//! ```text
//! 0 sim | replay  -> scan, depth (camera people) or people (ground truth), episode   <- plant motion (k-1)
//! 1 people        -> people (from depth and scan; camera people only)
//! 2 groups        -> groups
//! 3 observe       -> observation                                                    <- base state (k-1)
//! 4 policy        -> command
//! 5 safety        -> safe command
//! 6 watchdog      -> watchdog status (sees every stage; tripped means the base commands zero)
//! 7 base          -> base state, plant motion (CAN master and the simulated drives)
//! ```

use sang_runtime::executor::StageSpec;
use sang_runtime::topics::idx;

/// Which cycle's message of a topic a stage reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lag {
    /// This cycle's: the producer runs earlier in the cycle.
    ThisCycle,
    /// The previous cycle's: the producer runs later in the cycle (the loop closes through it).
    PreviousCycle,
}

/// Where a run's people come from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum PeopleSource {
    /// The people stage: the shipped detector and orientation networks on the simulated depth
    /// camera, LiDAR legs outside the camera's view.
    #[default]
    Camera,
    /// The simulator's ground truth (every person, exact; flagged GROUND_TRUTH).
    GroundTruth,
}

impl PeopleSource {
    /// Every people source.
    pub const ALL: [Self; 2] = [Self::Camera, Self::GroundTruth];

    /// Name in recordings, reports and on the command line.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Camera => "camera",
            Self::GroundTruth => "ground-truth",
        }
    }

    /// Parses [`PeopleSource::name`].
    pub fn parse(s: &str) -> Result<Self, crate::Error> {
        Self::ALL.into_iter().find(|p| p.name() == s).ok_or_else(|| crate::Error::UnknownName {
            what: "people source",
            name: s.to_owned(),
            choices: "camera, ground-truth",
        })
    }

    /// The topics the source stage produces (what replay feeds back in).
    pub fn input_topics(self) -> impl Iterator<Item = usize> {
        outputs(stage::SOURCE, self)
    }

    /// Every topic a stack publishes, in publish order (a cycle is complete when all are there).
    pub const fn publish_order(self) -> &'static [usize] {
        match self {
            Self::Camera => &CAMERA_PUBLISH_ORDER,
            Self::GroundTruth => &PUBLISH_ORDER,
        }
    }
}

/// With which people source a stage runs, or a topic is one of its outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum With {
    /// Always.
    Any,
    /// Only with [`PeopleSource::Camera`].
    Camera,
    /// Only with [`PeopleSource::GroundTruth`].
    GroundTruth,
}

impl With {
    /// Present when the people come from `people`.
    pub const fn admits(self, people: PeopleSource) -> bool {
        match self {
            Self::Any => true,
            Self::Camera => matches!(people, PeopleSource::Camera),
            Self::GroundTruth => matches!(people, PeopleSource::GroundTruth),
        }
    }
}

/// One input of a stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Input {
    /// Topic index ([`sang_runtime::topics::idx`]).
    pub topic: usize,
    /// Which cycle's message.
    pub lag: Lag,
}

/// One output of a stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Output {
    /// Topic index ([`sang_runtime::topics::idx`]).
    pub topic: usize,
    /// With which people source the stage produces it.
    pub with: With,
}

/// One stage of the cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StageDecl {
    /// Name (the stage's [`sang_runtime::stage::Stage::name`], the node's name).
    pub name: &'static str,
    /// With which people source the stage runs.
    pub with: With,
    /// What it reads.
    pub inputs: &'static [Input],
    /// What it publishes, in publish order.
    pub outputs: &'static [Output],
    /// Deadline of one call, ns.
    pub budget_ns: u64,
    /// The watchdog watches its health (a slot of the watchdog's status, in run order). The people
    /// stage is not watched: a dead or hung people stage shows as stale people, which the watchdog
    /// checks as an input (and with ground-truth people it does not run at all).
    pub watched: bool,
}

const MS: u64 = 1_000_000;

const fn now(topic: usize) -> Input {
    Input { topic, lag: Lag::ThisCycle }
}
const fn prev(topic: usize) -> Input {
    Input { topic, lag: Lag::PreviousCycle }
}
const fn out(topic: usize) -> Output {
    Output { topic, with: With::Any }
}

/// The cycle, in run order.
pub const CYCLE: [StageDecl; 8] = [
    StageDecl {
        name: "sim",
        with: With::Any,
        inputs: &[prev(idx::PLANT_MOTION)],
        outputs: &[
            out(idx::SCAN),
            Output { topic: idx::DEPTH, with: With::Camera },
            Output { topic: idx::PEOPLE, with: With::GroundTruth },
            out(idx::EPISODE),
        ],
        // Without a simulated camera; [`stage_specs`] adds the camera's rendering.
        budget_ns: 20 * MS,
        watched: true,
    },
    StageDecl {
        name: "people",
        with: With::Camera,
        inputs: &[now(idx::SCAN), now(idx::DEPTH)],
        outputs: &[out(idx::PEOPLE)],
        budget_ns: 30 * MS,
        watched: false,
    },
    StageDecl {
        name: "groups",
        with: With::Any,
        inputs: &[now(idx::PEOPLE)],
        outputs: &[out(idx::GROUPS)],
        budget_ns: 10 * MS,
        watched: true,
    },
    StageDecl {
        name: "observe",
        with: With::Any,
        inputs: &[now(idx::PEOPLE), now(idx::GROUPS), prev(idx::BASE_STATE)],
        outputs: &[out(idx::OBSERVATION)],
        // A replan of the route (every tenth cycle) is at most three passes over its grid (the plan
        // and, where no way keeps the governed clearance, the widest-way pass and the fallback's
        // search): 2-3 ms each over the largest simulated halls on this machine, 7.1 ms at most
        // measured in `sang run` on a loaded machine.
        budget_ns: 10 * MS,
        watched: true,
    },
    StageDecl {
        name: "policy",
        with: With::Any,
        inputs: &[now(idx::OBSERVATION), now(idx::SCAN)],
        outputs: &[out(idx::CMD_VEL)],
        budget_ns: 10 * MS,
        watched: true,
    },
    StageDecl {
        name: "safety",
        with: With::Any,
        inputs: &[now(idx::CMD_VEL), now(idx::SCAN)],
        outputs: &[out(idx::SAFE_CMD)],
        budget_ns: 2 * MS,
        watched: true,
    },
    StageDecl {
        name: "watchdog",
        with: With::Any,
        inputs: &[
            now(idx::SCAN),
            now(idx::PEOPLE),
            now(idx::GROUPS),
            now(idx::OBSERVATION),
            now(idx::CMD_VEL),
            now(idx::SAFE_CMD),
            prev(idx::BASE_STATE),
        ],
        outputs: &[out(idx::WATCHDOG)],
        budget_ns: MS,
        watched: false,
    },
    StageDecl {
        name: "base",
        with: With::Any,
        inputs: &[now(idx::SAFE_CMD), now(idx::WATCHDOG)],
        outputs: &[out(idx::BASE_STATE), out(idx::PLANT_MOTION)],
        budget_ns: 5 * MS,
        watched: true,
    },
];

/// Number of stages.
pub const N_STAGES: usize = CYCLE.len();

const fn same(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

/// The index in [`CYCLE`] of the stage named `name` (a compile error for a name not in it).
pub const fn index_of(name: &str) -> usize {
    let mut i = 0;
    while i < N_STAGES {
        if same(CYCLE[i].name, name) {
            return i;
        }
        i += 1;
    }
    panic!("no such stage in the cycle table")
}

/// Stage indices: positions in [`CYCLE`], which is the run order.
pub mod stage {
    use super::index_of;
    /// Simulator or replay source.
    pub const SOURCE: usize = index_of("sim");
    /// People from depth and scan (camera people only).
    pub const PEOPLE: usize = index_of("people");
    /// Groups.
    pub const GROUPS: usize = index_of("groups");
    /// Observation.
    pub const OBSERVE: usize = index_of("observe");
    /// Policy.
    pub const POLICY: usize = index_of("policy");
    /// Safety governor.
    pub const SAFETY: usize = index_of("safety");
    /// Watchdog.
    pub const WATCHDOG: usize = index_of("watchdog");
    /// Base (CAN).
    pub const BASE: usize = index_of("base");
}

/// Whether stage `s` runs when the people come from `people`.
pub const fn runs(s: usize, people: PeopleSource) -> bool {
    CYCLE[s].with.admits(people)
}

/// Whether stage `s` publishes `topic` when the people come from `people`.
pub const fn publishes(s: usize, topic: usize, people: PeopleSource) -> bool {
    if !runs(s, people) {
        return false;
    }
    let o = CYCLE[s].outputs;
    let mut i = 0;
    while i < o.len() {
        if o[i].topic == topic && o[i].with.admits(people) {
            return true;
        }
        i += 1;
    }
    false
}

/// The stage that publishes `topic` when the people come from `people`, if one does.
pub const fn producer(topic: usize, people: PeopleSource) -> Option<usize> {
    let mut s = 0;
    while s < N_STAGES {
        if publishes(s, topic, people) {
            return Some(s);
        }
        s += 1;
    }
    None
}

/// The topics stage `s` publishes when the people come from `people`, in publish order.
pub fn outputs(s: usize, people: PeopleSource) -> impl Iterator<Item = usize> {
    let run = s < N_STAGES && runs(s, people);
    CYCLE
        .get(s)
        .map_or(&[][..], |d| d.outputs)
        .iter()
        .filter(move |o| run && o.with.admits(people))
        .map(|o| o.topic)
}

/// The inputs of stage `s` (none for an index outside the table).
pub fn inputs(s: usize) -> &'static [Input] {
    CYCLE.get(s).map_or(&[], |d| d.inputs)
}

const fn publish_count(people: PeopleSource) -> usize {
    let mut n = 0;
    let mut s = 0;
    while s < N_STAGES {
        let o = CYCLE[s].outputs;
        let mut i = 0;
        while i < o.len() {
            if publishes(s, o[i].topic, people) {
                n += 1;
            }
            i += 1;
        }
        s += 1;
    }
    n
}

/// Every topic published when the people come from `people`: each stage's outputs, stages in run
/// order. This is the order of the replay digest and of the recording.
pub const fn publish_order<const N: usize>(people: PeopleSource) -> [usize; N] {
    assert!(N == publish_count(people));
    let mut order = [0; N];
    let mut n = 0;
    let mut s = 0;
    while s < N_STAGES {
        let o = CYCLE[s].outputs;
        let mut i = 0;
        while i < o.len() {
            if publishes(s, o[i].topic, people) {
                order[n] = o[i].topic;
                n += 1;
            }
            i += 1;
        }
        s += 1;
    }
    order
}

/// Every topic a stack with ground-truth people publishes, in publish order.
pub const PUBLISH_ORDER: [usize; publish_count(PeopleSource::GroundTruth)] =
    publish_order(PeopleSource::GroundTruth);
/// Every topic a stack with camera people publishes, in publish order.
pub const CAMERA_PUBLISH_ORDER: [usize; publish_count(PeopleSource::Camera)] =
    publish_order(PeopleSource::Camera);

const fn watched_count() -> usize {
    let mut n = 0;
    let mut s = 0;
    while s < N_STAGES {
        if CYCLE[s].watched {
            n += 1;
        }
        s += 1;
    }
    n
}

/// Number of stages the watchdog watches.
pub const N_WATCHED: usize = watched_count();

const fn watched() -> [usize; N_WATCHED] {
    let mut w = [0; N_WATCHED];
    let mut n = 0;
    let mut s = 0;
    while s < N_STAGES {
        if CYCLE[s].watched {
            w[n] = s;
            n += 1;
        }
        s += 1;
    }
    w
}

/// The stages the watchdog watches, by slot of its status (`last_cycle[i]`, `trip_stage`): the
/// watched stages in run order.
pub const WATCHED: [usize; N_WATCHED] = watched();

/// Depth of stage `s` in the cycle when the people come from `people`: one more than the deepest
/// producer of its this-cycle inputs (1 for a stage that reads only the previous cycle). A node at
/// depth d waits for its inputs at most d input units after the tick, so when a producer gives up
/// waiting and publishes on stale inputs, its consumers still see that output.
pub const fn depth(s: usize, people: PeopleSource) -> u32 {
    let ins = CYCLE[s].inputs;
    let mut d = 0;
    let mut i = 0;
    while i < ins.len() {
        if matches!(ins[i].lag, Lag::ThisCycle) {
            if let Some(p) = producer(ins[i].topic, people) {
                let pd = depth(p, people);
                if pd > d {
                    d = pd;
                }
            }
        }
        i += 1;
    }
    d + 1
}

const fn names() -> [&'static str; N_STAGES] {
    let mut n = [""; N_STAGES];
    let mut s = 0;
    while s < N_STAGES {
        n[s] = CYCLE[s].name;
        s += 1;
    }
    n
}

/// Stage names, by index: what `sang-node` (and `sang node`) accepts.
pub const NODE_STAGES: [&str; N_STAGES] = names();

/// The table works as a run order: for both people sources, every this-cycle input of a running
/// stage is published by an earlier stage, every previous-cycle input by some stage, and no topic
/// by two stages.
const fn valid() -> bool {
    let mut p = 0;
    while p < PeopleSource::ALL.len() {
        let people = PeopleSource::ALL[p];
        let mut s = 0;
        while s < N_STAGES {
            if runs(s, people) {
                let ins = CYCLE[s].inputs;
                let mut i = 0;
                while i < ins.len() {
                    match (producer(ins[i].topic, people), ins[i].lag) {
                        (Some(q), Lag::ThisCycle) if q < s => {}
                        (Some(_), Lag::PreviousCycle) => {}
                        _ => return false,
                    }
                    i += 1;
                }
                let o = CYCLE[s].outputs;
                let mut i = 0;
                while i < o.len() {
                    let mut q = s + 1;
                    while q < N_STAGES {
                        if publishes(s, o[i].topic, people) && publishes(q, o[i].topic, people) {
                            return false;
                        }
                        q += 1;
                    }
                    i += 1;
                }
            }
            s += 1;
        }
        p += 1;
    }
    true
}
const _: () = assert!(valid(), "the cycle table is not a valid run order");
const _: () = assert!(N_STAGES <= sang_runtime::message::MAX_STAGES);

/// Deadline of the source stage without a simulated camera.
pub const SOURCE_BUDGET_NS: u64 = CYCLE[stage::SOURCE].budget_ns;
/// Deadline of a cycle without a simulated camera: half the period, leaving the rest for transport
/// and recording. Also the deadline of a lockstep cycle's onboard part (the simulator left out).
pub const CYCLE_BUDGET_NS: u64 = 50 * MS;
/// What rendering the simulated 640x480 depth image adds to the source stage's deadline, and so to
/// the cycle's (the sim stage of `sang run` takes p50 7 ms, p99 21 ms on this 2-core machine, most of
/// it rendering; more when the machine is loaded). A real camera hands its frame over;
/// this is the simulator's cost, not onboard work, so it widens the deadlines rather than counting
/// as misses of the onboard stages.
pub const SIM_CAMERA_NS: u64 = 45 * MS;

/// Per-stage deadlines of the 100 ms cycle, by stage index (`source` is `sim` or `replay`, the
/// source stage's name; a live run with camera people renders the depth image in the source).
pub fn stage_specs(source: &'static str, people: PeopleSource) -> [StageSpec; N_STAGES] {
    let render = if source == "sim" && people == PeopleSource::Camera { SIM_CAMERA_NS } else { 0 };
    core::array::from_fn(|s| match s {
        stage::SOURCE => StageSpec { name: source, budget_ns: CYCLE[s].budget_ns + render },
        _ => StageSpec { name: CYCLE[s].name, budget_ns: CYCLE[s].budget_ns },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tables this one replaced, written out by hand in the old stage numbering (source 0,
    /// groups 1, observe 2, policy 3, safety 4, base 5, watchdog 6, people 7): the derived tables
    /// must be these, renumbered, so that a run publishes, records and digests the same bytes.
    const OLD_ORDER: [usize; 8] = [
        stage::SOURCE,
        stage::GROUPS,
        stage::OBSERVE,
        stage::POLICY,
        stage::SAFETY,
        stage::BASE,
        stage::WATCHDOG,
        stage::PEOPLE,
    ];

    #[test]
    fn the_publish_orders_are_the_ones_recordings_were_made_with() {
        assert_eq!(
            PUBLISH_ORDER,
            [
                idx::SCAN,
                idx::PEOPLE,
                idx::EPISODE,
                idx::GROUPS,
                idx::OBSERVATION,
                idx::CMD_VEL,
                idx::SAFE_CMD,
                idx::WATCHDOG,
                idx::BASE_STATE,
                idx::PLANT_MOTION,
            ]
        );
        assert_eq!(
            CAMERA_PUBLISH_ORDER,
            [
                idx::SCAN,
                idx::DEPTH,
                idx::EPISODE,
                idx::PEOPLE,
                idx::GROUPS,
                idx::OBSERVATION,
                idx::CMD_VEL,
                idx::SAFE_CMD,
                idx::WATCHDOG,
                idx::BASE_STATE,
                idx::PLANT_MOTION,
            ]
        );
    }

    #[test]
    fn the_indices_are_the_run_order_and_people_runs_second() {
        assert_eq!(
            [stage::SOURCE, stage::PEOPLE, stage::GROUPS, stage::OBSERVE, stage::POLICY, stage::SAFETY],
            [0, 1, 2, 3, 4, 5]
        );
        assert_eq!([stage::WATCHDOG, stage::BASE], [6, 7]);
        assert_eq!(
            NODE_STAGES,
            ["sim", "people", "groups", "observe", "policy", "safety", "watchdog", "base"]
        );
    }

    #[test]
    fn the_watchdog_watches_the_stages_in_the_slots_its_status_was_recorded_with() {
        assert_eq!(
            WATCHED,
            [stage::SOURCE, stage::GROUPS, stage::OBSERVE, stage::POLICY, stage::SAFETY, stage::BASE]
        );
    }

    #[test]
    fn node_depths_are_the_hand_written_ones() {
        // STAGE_DEPTH with ground-truth people; with camera people every stage after the people
        // node was one unit deeper.
        let old_depth = [1, 2, 3, 4, 5, 7, 6, 2];
        for (old, &s) in OLD_ORDER.iter().enumerate() {
            if s != stage::PEOPLE {
                assert_eq!(depth(s, PeopleSource::GroundTruth), old_depth[old], "{}", CYCLE[s].name);
            }
            let camera = old_depth[old] + u32::from(s != stage::SOURCE && s != stage::PEOPLE);
            assert_eq!(depth(s, PeopleSource::Camera), camera, "{}", CYCLE[s].name);
        }
    }

    #[test]
    fn subscriptions_and_publications_are_the_hand_written_ones() {
        let old_outputs: [&[usize]; 8] = [
            &[idx::SCAN, idx::PEOPLE, idx::EPISODE],
            &[idx::GROUPS],
            &[idx::OBSERVATION],
            &[idx::CMD_VEL],
            &[idx::SAFE_CMD],
            &[idx::BASE_STATE, idx::PLANT_MOTION],
            &[idx::WATCHDOG],
            &[idx::PEOPLE],
        ];
        let old_inputs: [&[(usize, bool)]; 8] = [
            &[(idx::PLANT_MOTION, true)],
            &[(idx::PEOPLE, false)],
            &[(idx::PEOPLE, false), (idx::GROUPS, false), (idx::BASE_STATE, true)],
            &[(idx::OBSERVATION, false), (idx::SCAN, false)],
            &[(idx::CMD_VEL, false), (idx::SCAN, false)],
            &[(idx::SAFE_CMD, false), (idx::WATCHDOG, false)],
            &[
                (idx::SCAN, false),
                (idx::PEOPLE, false),
                (idx::GROUPS, false),
                (idx::OBSERVATION, false),
                (idx::CMD_VEL, false),
                (idx::SAFE_CMD, false),
                (idx::BASE_STATE, true),
            ],
            &[(idx::SCAN, false), (idx::DEPTH, false)],
        ];
        for (old, &s) in OLD_ORDER.iter().enumerate() {
            let ins: Vec<(usize, bool)> =
                inputs(s).iter().map(|i| (i.topic, i.lag == Lag::PreviousCycle)).collect();
            assert_eq!(ins, old_inputs[old], "{}", CYCLE[s].name);
            if s != stage::PEOPLE {
                let outs: Vec<usize> = outputs(s, PeopleSource::GroundTruth).collect();
                assert_eq!(outs, old_outputs[old], "{}", CYCLE[s].name);
            }
        }
        let source: Vec<usize> = PeopleSource::Camera.input_topics().collect();
        assert_eq!(source, [idx::SCAN, idx::DEPTH, idx::EPISODE]);
        assert_eq!(outputs(stage::PEOPLE, PeopleSource::Camera).collect::<Vec<_>>(), [idx::PEOPLE]);
        assert_eq!(outputs(stage::PEOPLE, PeopleSource::GroundTruth).count(), 0);
        assert_eq!(outputs(N_STAGES, PeopleSource::Camera).count(), 0);
    }

    #[test]
    fn deadlines_are_the_hand_written_ones() {
        let old_ms = [20, 10, 10, 10, 2, 5, 1, 30];
        for people in PeopleSource::ALL {
            for source in ["sim", "replay"] {
                let specs = stage_specs(source, people);
                for (old, &s) in OLD_ORDER.iter().enumerate() {
                    let camera = source == "sim" && people == PeopleSource::Camera && s == stage::SOURCE;
                    let ms = old_ms[old] + if camera { 45 } else { 0 };
                    assert_eq!(specs[s].budget_ns, ms * MS, "{}", CYCLE[s].name);
                    let name = if s == stage::SOURCE { source } else { CYCLE[s].name };
                    assert_eq!(specs[s].name, name);
                }
            }
        }
    }

    #[test]
    fn a_topic_has_one_producer_per_people_source() {
        assert_eq!(producer(idx::PEOPLE, PeopleSource::GroundTruth), Some(stage::SOURCE));
        assert_eq!(producer(idx::PEOPLE, PeopleSource::Camera), Some(stage::PEOPLE));
        assert_eq!(producer(idx::DEPTH, PeopleSource::GroundTruth), None);
        assert_eq!(producer(idx::CLOCK, PeopleSource::Camera), None);
    }
}
