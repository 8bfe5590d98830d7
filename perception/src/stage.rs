//! The groups stage: [`People`] of a cycle -> [`Groups`], with AHC or GROWL/iGROWL behind one
//! [`sang_runtime::stage::Stage`]. Built once (detector, frame and grouping buffers), then
//! allocation-free per cycle like the detectors it wraps.

use sang_runtime::message::{Groups, People, PersonMsg, Stamped};
use sang_runtime::stage::{Cycle, Lifecycle, Stage, StageError};

use crate::ahc::{AhcConfig, AhcDetector, AhcError};
use crate::growl::{Decoder, GrowlDetector, GrowlModel};
use crate::scene::{Frame, Grouping, Person};

/// Which detector the stage runs.
#[derive(Debug)]
pub enum GroupDetector {
    /// Agglomerative clustering (boxed: its buffers are large, and the two variants differ in size).
    Ahc(Box<AhcDetector>),
    /// GROWL (one member) or iGROWL (an ensemble), whichever the model holds.
    Growl(Box<GrowlDetector>),
}

impl GroupDetector {
    /// AHC with `config`.
    pub fn ahc(config: AhcConfig) -> Result<Self, AhcError> {
        Ok(Self::Ahc(Box::new(AhcDetector::new(config)?)))
    }
    /// GROWL/iGROWL from `model` with the thesis's threshold decoder.
    pub fn growl(model: &GrowlModel) -> Self {
        Self::Growl(Box::new(GrowlDetector::new(model, Decoder::Threshold)))
    }
    /// Short name for reports.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Ahc(_) => "ahc",
            Self::Growl(g) if g.members() > 1 => "igrowl",
            Self::Growl(_) => "growl",
        }
    }
}

/// Counters of the groups stage.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GroupsCounters {
    /// Cycles run.
    pub cycles: u64,
    /// Cycles whose people were missing, faulted or stale.
    pub unavailable: u64,
    /// Cycles the detector rejected (non-finite or out-of-range people).
    pub detector_errors: u64,
}

/// People -> groups.
#[derive(Debug)]
pub struct GroupsStage {
    detector: GroupDetector,
    frame: Frame,
    grouping: Grouping,
    counters: GroupsCounters,
}

fn person_of(p: &PersonMsg) -> Person {
    let q = Person::new(p.id, p.x, p.y, p.theta);
    if p.flags & PersonMsg::HAS_HEAD != 0 {
        q.with_head(p.theta_head)
    } else {
        q
    }
}

impl GroupsStage {
    /// The stage around `detector`.
    pub fn new(detector: GroupDetector) -> Self {
        Self {
            detector,
            frame: Frame::new(0.0),
            grouping: Grouping::default(),
            counters: GroupsCounters::default(),
        }
    }
    /// The detector.
    pub fn detector(&self) -> &GroupDetector {
        &self.detector
    }
    /// Counters.
    pub fn counters(&self) -> GroupsCounters {
        self.counters
    }
}

impl Lifecycle for GroupsStage {
    /// Nothing: each cycle's groups come from that cycle's people alone.
    fn reset(&mut self) {}
}

impl Stage for GroupsStage {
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
        self.counters.cycles += 1;
        out.payload = Groups::default();
        if !people.header.current(cycle.k) {
            self.counters.unavailable += 1;
            return Err(StageError::Unavailable("people"));
        }
        out.header = cycle.header();
        out.header.t_source_ns = people.header.t_source_ns;
        self.frame.clear();
        self.frame.t = cycle.t_ns as f64 * 1e-9;
        for p in people.payload.as_slice() {
            // Both capacities are MAX_PEOPLE, so this cannot overflow; a refusal is still counted.
            if self.frame.push(person_of(p)).is_err() {
                out.header.add_dropped(1);
            }
        }
        if self.frame.is_empty() {
            return Ok(());
        }
        let r = match &mut self.detector {
            GroupDetector::Ahc(d) => {
                d.detect(&self.frame, &mut self.grouping).map_err(|_| "AHC rejected the people")
            }
            GroupDetector::Growl(d) => {
                d.detect(&self.frame, &mut self.grouping).map_err(|_| "GROWL rejected the people")
            }
        };
        if let Err(why) = r {
            self.counters.detector_errors += 1;
            return Err(StageError::BadInput(why));
        }
        let labels = self.grouping.labels();
        for (o, &l) in out.payload.labels.iter_mut().zip(labels) {
            *o = u32::from(l);
        }
        out.payload.count = labels.len() as u32;
        out.payload.n_groups = self.grouping.group_count() as u32;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn people(cycle: u64, pts: &[(f32, f32, f32)]) -> Stamped<People> {
        let mut m = Stamped::new(Cycle { k: cycle, t_ns: 0 }.header(), People::default());
        for (i, &(x, y, theta)) in pts.iter().enumerate() {
            assert!(m.payload.push(PersonMsg { id: i as u32, x, y, theta, ..Default::default() }));
        }
        m
    }

    #[test]
    fn two_facing_pairs_far_apart_are_two_groups_and_bad_input_is_an_error() {
        let mut st = GroupsStage::new(GroupDetector::ahc(AhcConfig::default()).unwrap());
        let pi = core::f32::consts::PI;
        let inp = people(3, &[(0.0, 0.0, 0.0), (0.8, 0.0, pi), (6.0, 0.0, 0.0), (6.8, 0.0, pi)]);
        let mut out = Stamped::default();
        st.process(Cycle { k: 3, t_ns: 0 }, &inp, &mut out).unwrap();
        assert_eq!(out.payload.count, 4);
        assert_eq!(out.payload.n_groups, 2);
        assert_eq!(out.payload.labels(), &[0, 0, 1, 1]);
        // Stale people (last cycle's) are refused, not reused.
        assert_eq!(
            sang_runtime::stage::run(&mut st, Cycle { k: 4, t_ns: 0 }, &inp, &mut out),
            Err(StageError::Unavailable("people"))
        );
        assert!(!out.header.usable(), "refused people give FAULT groups");
        let nan = people(5, &[(f32::NAN, 0.0, 0.0), (1.0, 0.0, 0.0)]);
        assert!(matches!(st.process(Cycle { k: 5, t_ns: 0 }, &nan, &mut out), Err(StageError::BadInput(_))));
        assert_eq!(st.counters().detector_errors, 1);
        let empty = people(6, &[]);
        st.process(Cycle { k: 6, t_ns: 0 }, &empty, &mut out).unwrap();
        assert_eq!((out.payload.count, out.payload.n_groups), (0, 0));
    }
}
