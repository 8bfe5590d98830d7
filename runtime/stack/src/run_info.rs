//! What a run was configured with ([`RunInfo`]), written into its recording as metadata and read
//! back by replay, which rebuilds the same stages from it.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{bail, Context};
use sang_planner::map::KnownMap;
use sang_planner::observe::ObserveConfig;
use sang_planner::robot::RobotState;
use sang_planner::route::RouteConfig;

use crate::graph::PeopleSource;
use crate::robot::{fnv1a, GroupsMethod};

/// What a run (or its replay) was configured with; written into the recording as metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct RunInfo {
    /// Scenario name.
    pub scenario: String,
    /// Episode seed.
    pub seed: u64,
    /// Group detector.
    pub groups: GroupsMethod,
    /// Where the people come from.
    pub people: PeopleSource,
    /// Policy file.
    pub policy_path: PathBuf,
    /// FNV-1a of the policy file.
    pub policy_fnv: u64,
    /// The observation stage's map, goal and start pose.
    pub observe: ObserveConfig,
    /// The simulated crowd's bounding box `(x_min, y_min, x_max, y_max)` the hall was built around:
    /// simulator truth, kept in the recording's metadata; nothing onboard reads it.
    pub crowd: [f32; 4],
    /// Boot cycles the base took before the mission's cycle 0 ([`crate::stack::booted_base`]; `None` in
    /// recordings made before the boot phase). A replay boots again and must take as many.
    pub base_boot_cycles: Option<u64>,
}

/// Metadata record name of a run.
pub const RUN_METADATA: &str = "sang.run";

/// Metadata key of the checksum over the other keys of [`RunInfo::to_metadata`].
const CHECKSUM_KEY: &str = "fnv1a";

/// FNV-1a over `key=value` lines in key order.
fn metadata_checksum(m: &BTreeMap<String, String>) -> String {
    let text: String = m.iter().map(|(k, v)| format!("{k}={v}\n")).collect();
    format!("{:016x}", fnv1a(text.as_bytes()))
}

fn bits(v: f32) -> String {
    format!("{:08x}", v.to_bits())
}

fn unbits(m: &BTreeMap<String, String>, key: &str) -> anyhow::Result<f32> {
    let s = m.get(key).with_context(|| format!("recording metadata has no `{key}`"))?;
    let b = u32::from_str_radix(s, 16)
        .with_context(|| format!("metadata `{key}` = {s:?} is not hex f32 bits"))?;
    Ok(f32::from_bits(b))
}

impl RunInfo {
    /// As metadata key-value pairs (floats as their exact bits, so replay rebuilds the same stage).
    pub fn to_metadata(&self) -> BTreeMap<String, String> {
        let o = &self.observe;
        let w = &o.map;
        let mut m = BTreeMap::new();
        let mut put = |k: &str, v: String| {
            m.insert(k.to_owned(), v);
        };
        put("format", "sang-run-v1".into());
        put("scenario", self.scenario.clone());
        put("seed", self.seed.to_string());
        put("groups", self.groups.name().into());
        put("people", self.people.name().into());
        put("policy_path", self.policy_path.display().to_string());
        put("policy_fnv", format!("{:016x}", self.policy_fnv));
        put("labels", o.labels.to_string());
        if let Some(b) = self.base_boot_cycles {
            put("base_boot_cycles", b.to_string());
        }
        if let Some(r) = &o.route {
            put("route_clearance_m", bits(r.clearance_m));
            put("route_robot_radius_m", bits(r.robot_radius_m));
            put("route_lookahead_m", bits(r.lookahead_m));
            put("route_replan_steps", r.replan_steps.to_string());
            put("route_cell_m", bits(r.cell_m));
            put("route_comfort_m", bits(r.comfort_m));
            put("route_comfort_steps", bits(r.comfort_steps));
            put("route_ospace_steps", bits(r.ospace_steps));
            put("route_fallback_step_m", bits(r.fallback_step_m));
            put("route_fallback_min_m", bits(r.fallback_min_m));
            put("route_linger_steps", r.linger_steps.to_string());
        }
        for (k, v) in [
            ("world_x_min", w.x_min),
            ("world_y_min", w.y_min),
            ("world_x_max", w.x_max),
            ("world_y_max", w.y_max),
            ("crowd_x_min", self.crowd[0]),
            ("crowd_y_min", self.crowd[1]),
            ("crowd_x_max", self.crowd[2]),
            ("crowd_y_max", self.crowd[3]),
            ("goal_x", o.goal[0]),
            ("goal_y", o.goal[1]),
            ("start_x", o.start.x),
            ("start_y", o.start.y),
            ("start_theta", o.start.theta),
        ] {
            put(k, bits(v));
        }
        let sum = metadata_checksum(&m);
        m.insert(CHECKSUM_KEY.to_owned(), sum);
        m
    }

    /// Reads [`RunInfo::to_metadata`] back.
    pub fn from_metadata(m: &BTreeMap<String, String>) -> anyhow::Result<Self> {
        let get = |k: &str| m.get(k).with_context(|| format!("recording metadata has no `{k}`"));
        // Metadata records sit outside the recording's CRC-checked chunks; recordings made before
        // the checksum existed have none and are read as they are.
        if let Some(sum) = m.get(CHECKSUM_KEY) {
            let mut rest = m.clone();
            rest.remove(CHECKSUM_KEY);
            if *sum != metadata_checksum(&rest) {
                bail!("the recording's `{RUN_METADATA}` metadata is corrupt (its checksum does not match)");
            }
        }
        if get("format")? != "sang-run-v1" {
            bail!("recording metadata format {:?} is not sang-run-v1", get("format")?);
        }
        let f = |k: &str| unbits(m, k);
        // A key that older recordings lack: `absent` where they have none.
        let f_or = |k: &str, absent: f32| if m.contains_key(k) { f(k) } else { Ok(absent) };
        let map = KnownMap::new(f("world_x_min")?, f("world_y_min")?, f("world_x_max")?, f("world_y_max")?);
        let crowd = [f("crowd_x_min")?, f("crowd_y_min")?, f("crowd_x_max")?, f("crowd_y_max")?];
        let mut start = RobotState::new(f("start_x")?, f("start_y")?, 0.0);
        // Bit-exact: the recorded theta was already wrapped.
        start.theta = f("start_theta")?;
        Ok(Self {
            scenario: get("scenario")?.clone(),
            seed: get("seed")?.parse().context("metadata `seed`")?,
            groups: GroupsMethod::parse(get("groups")?)?,
            // Recordings made before the people stage existed had ground-truth people.
            people: m.get("people").map_or(Ok(PeopleSource::GroundTruth), |s| PeopleSource::parse(s))?,
            policy_path: PathBuf::from(get("policy_path")?),
            policy_fnv: u64::from_str_radix(get("policy_fnv")?, 16).context("metadata `policy_fnv`")?,
            observe: ObserveConfig {
                map,
                goal: [f("goal_x")?, f("goal_y")?],
                start,
                labels: get("labels")? == "true",
                // Recordings made before route guidance steered towards the goal.
                route: match m.get("route_clearance_m") {
                    None => None,
                    Some(_) => Some(RouteConfig {
                        clearance_m: f("route_clearance_m")?,
                        robot_radius_m: f("route_robot_radius_m")?,
                        lookahead_m: f("route_lookahead_m")?,
                        replan_steps: get("route_replan_steps")?
                            .parse()
                            .context("metadata `route_replan_steps`")?,
                        cell_m: f("route_cell_m")?,
                        comfort_m: f("route_comfort_m")?,
                        comfort_steps: f("route_comfort_steps")?,
                        // Recordings made before the route went round groups.
                        ospace_steps: f_or("route_ospace_steps", 0.0)?,
                        // Recordings made before the fallback headed for the goal where no way
                        // kept the clearance.
                        fallback_step_m: f_or("route_fallback_step_m", 0.0)?,
                        fallback_min_m: f_or("route_fallback_min_m", 0.0)?,
                        // Recordings made before the route led out of o-spaces the robot lingered in.
                        linger_steps: match m.get("route_linger_steps") {
                            Some(v) => v.parse().context("metadata `route_linger_steps`")?,
                            None => 0,
                        },
                    }),
                },
            },
            crowd,
            base_boot_cycles: match m.get("base_boot_cycles") {
                None => None,
                Some(s) => Some(s.parse().context("metadata `base_boot_cycles`")?),
            },
        })
    }
}
