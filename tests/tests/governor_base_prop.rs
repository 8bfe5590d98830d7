//! Property: whatever command sequence reaches the safety governor (NaN, infinities, huge values,
//! sign flips), no frame the base driver puts on the CAN bus asks a wheel for more than the limits,
//! and every governor output is finite. Read back from the candump log, as the fault suite does.

use std::time::Duration;

use proptest::prelude::*;
use sang_drivers::can::{BaseConfig, CandumpWriter};
use sang_drivers::stage::{BaseInput, CandumpSink, SimBase, SimBaseOutput};
use sang_planner::robot::PolicyKind;
use sang_planner::safety::{SafetyGovernor, ScanInput, VelocityCommand};
use sang_runtime::message::{SafeCommand, Stamped};
use sang_runtime::stage::{Cycle, Stage};
use sang_stack::faults::{rpdo_targets, SharedLog};
use sang_stack::robot::safety_config;

fn any_value() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => -3.0f32..3.0,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
        1 => -1e30f32..1e30,
        1 => Just(f32::MAX),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn no_command_above_the_limits_or_non_finite_reaches_the_bus(
        cmds in proptest::collection::vec((any_value(), any_value(), any::<bool>()), 20..120)
    ) {
        let cfg = safety_config(PolicyKind::Sang);
        let mut gov = SafetyGovernor::new(cfg).unwrap();
        let base_cfg = BaseConfig::default();
        let mut base = SimBase::new(base_cfg, Duration::from_millis(100), 10).unwrap();
        // Booted before the mission, as the stack does: every cycle below can reach the wheels.
        base.boot().unwrap();
        let log = SharedLog::default();
        base.set_candump(Some(CandumpWriter::new(CandumpSink(Box::new(log.clone())), "vcan0")));
        let scan = ScanInput::from_ranges(&[30.0; 240], -2.09, 0.0175, 0.05).unwrap();
        let mut input = BaseInput::default();
        let mut out = SimBaseOutput::default();
        for (k, &(v, w, present)) in cmds.iter().enumerate() {
            let c = Cycle { k: k as u64, t_ns: k as u64 * 100_000_000 };
            let s = gov.process(present.then_some(VelocityCommand { v, w }), Some(&scan));
            prop_assert!(s.v.is_finite() && s.w.is_finite(), "cycle {k}: {s:?}");
            prop_assert!(s.v <= cfg.v_max && s.v >= cfg.v_min && s.w.abs() <= cfg.w_max, "cycle {k}: {s:?}");
            input.safe = Stamped::new(c.header(), SafeCommand { v: s.v, w: s.w, flags: s.flags, reserved: 0 });
            input.watchdog.header = c.header();
            base.process(c, &input, &mut out).unwrap();
        }
        let wheel = (cfg.v_max + cfg.w_max * 0.5 * base_cfg.track_width_m).min(base_cfg.max_wheel_speed_mps);
        let max = (f64::from(wheel) * base_cfg.counts_per_metre() * 1.0001).ceil();
        let targets = rpdo_targets(&log.text(), [base_cfg.left_node, base_cfg.right_node]).unwrap();
        prop_assert!(!targets.is_empty());
        for (t, v) in &targets {
            for x in v.iter().flatten() {
                prop_assert!(f64::from(*x).abs() <= max, "{t:?}: target {x} above {max}");
            }
        }
    }
}
