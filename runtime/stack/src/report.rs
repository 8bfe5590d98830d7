//! Latency and allocation figures of an executor, as printed by `sang run` / `sang bench latency`.

use sang_runtime::clock::TimeSource;
use sang_runtime::executor::LockstepExecutor;
use serde_json::{json, Value};

/// One stage's figures.
#[derive(Debug, Clone, PartialEq)]
pub struct StageReport {
    /// Stage name.
    pub name: &'static str,
    /// Calls.
    pub runs: u64,
    /// Calls that failed.
    pub errors: u64,
    /// Calls over the stage's deadline.
    pub overruns: u64,
    /// Median, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// 99.9th percentile, µs.
    pub p999_us: f64,
    /// Longest, µs.
    pub max_us: f64,
    /// Heap allocations inside the stage per call.
    pub allocs_per_cycle: f64,
    /// Onboard work; `false` for the simulator in a lockstep run, whose figures are reported apart
    /// and left out of the deadline misses and allocations of the onboard stack.
    pub onboard: bool,
}

/// The executor's figures.
#[derive(Debug, Clone, PartialEq)]
pub struct LatencyReport {
    /// Per stage, in cycle order.
    pub stages: Vec<StageReport>,
    /// Cycles.
    pub cycles: u64,
    /// Whole cycle (source to base command), µs.
    pub e2e_p50_us: f64,
    /// Whole cycle p99, µs.
    pub e2e_p99_us: f64,
    /// Whole cycle p99.9, µs.
    pub e2e_p999_us: f64,
    /// Longest cycle, µs.
    pub e2e_max_us: f64,
    /// Onboard deadline misses: onboard stages' overruns plus cycles whose onboard part overran
    /// (every miss when all stages are onboard).
    pub deadline_misses: u64,
    /// Allocations per cycle summed over onboard stages.
    pub allocs_per_cycle: f64,
    /// Each cycle less its off-board stages (the whole cycle when all are onboard), µs.
    pub onboard_p50_us: f64,
    pub onboard_p99_us: f64,
    pub onboard_p999_us: f64,
    pub onboard_max_us: f64,
    /// Deadline misses and allocations per cycle with the off-board stages counted too.
    pub all_deadline_misses: u64,
    pub all_allocs_per_cycle: f64,
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

impl LatencyReport {
    /// Reads `exec`'s histograms and counters (stages that never ran, such as the people stage with
    /// ground-truth people, are left out).
    pub fn of<T: TimeSource>(exec: &LockstepExecutor<T>) -> Self {
        let stages: Vec<StageReport> = exec
            .stages()
            .iter()
            .filter(|s| s.runs > 0)
            .map(|s| StageReport {
                name: s.name,
                runs: s.runs,
                errors: s.errors,
                overruns: s.overruns,
                p50_us: us(s.quantile_ns(0.5)),
                p99_us: us(s.quantile_ns(0.99)),
                p999_us: us(s.quantile_ns(0.999)),
                max_us: us(s.max_ns()),
                allocs_per_cycle: s.allocations as f64 / s.runs.max(1) as f64,
                onboard: s.onboard,
            })
            .collect();
        let h = exec.cycle_histogram();
        let ob = exec.onboard_cycle_histogram();
        let c = exec.counters();
        Self {
            allocs_per_cycle: stages.iter().filter(|s| s.onboard).map(|s| s.allocs_per_cycle).sum(),
            all_allocs_per_cycle: stages.iter().map(|s| s.allocs_per_cycle).sum(),
            onboard_p50_us: us(ob.value_at_quantile(0.5)),
            onboard_p99_us: us(ob.value_at_quantile(0.99)),
            onboard_p999_us: us(ob.value_at_quantile(0.999)),
            onboard_max_us: us(ob.max()),
            deadline_misses: exec.onboard_deadline_misses(),
            all_deadline_misses: exec.stage_overruns() + c.cycle_overruns,
            stages,
            cycles: c.cycles,
            e2e_p50_us: us(h.value_at_quantile(0.5)),
            e2e_p99_us: us(h.value_at_quantile(0.99)),
            e2e_p999_us: us(h.value_at_quantile(0.999)),
            e2e_max_us: us(h.max()),
        }
    }

    /// The stages that are not onboard work (the simulator in a lockstep run).
    pub fn offboard(&self) -> impl Iterator<Item = &StageReport> {
        self.stages.iter().filter(|s| !s.onboard)
    }

    /// `NAME_p50_us, NAME_p99_us, NAME_max_us, NAME_overruns, NAME_allocs_per_cycle` of every
    /// off-board stage, and the onboard cycle's `onboard_p50_us, onboard_p99_us, onboard_max_us`
    /// and `deadline_misses_with_offboard`, when there is an off-board stage: added beside the
    /// stable fields, whose meaning (onboard work) they explain.
    pub fn offboard_json(&self) -> serde_json::Map<String, Value> {
        let mut m = serde_json::Map::new();
        for s in self.offboard() {
            m.insert(format!("{}_p50_us", s.name), json!(s.p50_us));
            m.insert(format!("{}_p99_us", s.name), json!(s.p99_us));
            m.insert(format!("{}_max_us", s.name), json!(s.max_us));
            m.insert(format!("{}_overruns", s.name), json!(s.overruns));
            m.insert(format!("{}_allocs_per_cycle", s.name), json!(s.allocs_per_cycle));
        }
        if !m.is_empty() {
            m.insert("onboard_p50_us".into(), json!(self.onboard_p50_us));
            m.insert("onboard_p99_us".into(), json!(self.onboard_p99_us));
            m.insert("onboard_max_us".into(), json!(self.onboard_max_us));
            m.insert("deadline_misses_with_offboard".into(), json!(self.all_deadline_misses));
            m.insert("allocs_per_cycle_with_offboard".into(), json!(self.all_allocs_per_cycle));
        }
        m
    }

    /// `stages` as DESIGN.md names it: per stage `p50_us, p99_us, max_us, allocs_per_cycle` (plus
    /// `p999_us`, `errors`, `overruns`).
    pub fn stages_json(&self) -> Value {
        let mut m = serde_json::Map::new();
        for s in &self.stages {
            m.insert(
                s.name.to_owned(),
                json!({
                    "p50_us": s.p50_us, "p99_us": s.p99_us, "p999_us": s.p999_us, "max_us": s.max_us,
                    "allocs_per_cycle": s.allocs_per_cycle, "errors": s.errors, "overruns": s.overruns
                }),
            );
        }
        Value::Object(m)
    }

    /// A table for people.
    pub fn table(&self) -> String {
        // One row: name, p50 / p99 / p99.9 / max in us, allocations per cycle, errors, overruns.
        let row = |name: &str, us: [f64; 4], allocs: f64, errors: &dyn std::fmt::Display, overruns: u64| {
            format!(
                "{:<8} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>8.3} {:>7} {:>9}\n",
                name, us[0], us[1], us[2], us[3], allocs, errors, overruns
            )
        };
        let mut out = format!(
            "{:<8} {:>9} {:>9} {:>9} {:>9} {:>8} {:>7} {:>9}\n",
            "stage", "p50 us", "p99 us", "p99.9 us", "max us", "allocs/c", "errors", "overruns"
        );
        for s in &self.stages {
            let name = if s.onboard { s.name.to_owned() } else { format!("{}*", s.name) };
            let us = [s.p50_us, s.p99_us, s.p999_us, s.max_us];
            out += &row(&name, us, s.allocs_per_cycle, &s.errors, s.overruns);
        }
        let cycle_us = [self.e2e_p50_us, self.e2e_p99_us, self.e2e_p999_us, self.e2e_max_us];
        if self.offboard().next().is_some() {
            // The whole cycle (with the simulator), then its onboard part.
            out += &row("cycle", cycle_us, self.all_allocs_per_cycle, &"", self.all_deadline_misses);
            let onboard_us =
                [self.onboard_p50_us, self.onboard_p99_us, self.onboard_p999_us, self.onboard_max_us];
            out += &row("onboard", onboard_us, self.allocs_per_cycle, &"", self.deadline_misses);
            let names: Vec<&str> = self.offboard().map(|s| s.name).collect();
            out += &format!(
                "* simulator ({}), not onboard work: timed apart, left out of the onboard row\n",
                names.join(", ")
            );
            return out;
        }
        out += &row("cycle", cycle_us, self.allocs_per_cycle, &"", self.deadline_misses);
        out
    }
}
