//! The run recorder: every topic raw (the bit-exact record, [`Recorder`]) plus Foxglove channels so a
//! run opens in Foxglove: `foxglove.LaserScan` (the scan), `foxglove.SceneUpdate` (people with their
//! facing, group hulls, the robot, the hall and the goal), `foxglove.FrameTransform` (map -> odom
//! from the start pose, odom -> base_link from odometry) and `foxglove.RawImage` (the depth image,
//! every 4th pixel of every 4th row, `16UC1` millimetres: a quarter-size view; the raw topic keeps
//! every pixel).
//!
//! Foxglove messages are written as JSON with JSON-Schema schemas (Foxglove's documented
//! `jsonschema`/`json` encodings) through the `mcap` crate the recorder already uses, not with the
//! `foxglove` SDK crate: the SDK would add its whole dependency tree (protobuf, websocket server) to
//! the build for what is, here, a handful of message shapes. Each channel embeds the official JSON
//! schema of its type (copied from `@foxglove/schemas`, see `foxglove_schemas/README.md`; Foxglove
//! reads it, e.g. to decode `RawImage.data` from base64), and every message carries every field that
//! schema requires: `tools/tests/foxglove_schemas.rs` validates a recording against the official
//! schemas fetched from the npm registry. This sink allocates (JSON text); it is an I/O sink outside
//! the stages' zero-allocation contract, like the recorder itself.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use anyhow::Context;
use base64::Engine;
use sang_runtime::executor::{MessageSink, SinkError};
use sang_runtime::message::{BaseState, DepthImage, Groups, LidarScan, People, Stamped};
use sang_runtime::record::{ExtraChannel, Recorder};
use sang_runtime::stage::Cycle;
use sang_runtime::topics::{self, TopicInfo};
use serde_json::{json, Value};

use crate::run_info::{RunInfo, RUN_METADATA};

/// Chunk length of recordings, cycles (one second at 10 Hz): a crash loses at most this much.
pub const FLUSH_EVERY: u64 = 10;

/// The official JSON schemas of the Foxglove types written (`@foxglove/schemas` at the version pinned
/// in `tools/foxglove-schemas/package.json`, less their documentation text; see
/// `foxglove_schemas/README.md`), embedded in the recording as they are.
mod schema {
    pub const LASER_SCAN: &str = include_str!("foxglove_schemas/LaserScan.json");
    pub const SCENE_UPDATE: &str = include_str!("foxglove_schemas/SceneUpdate.json");
    pub const FRAME_TRANSFORM: &str = include_str!("foxglove_schemas/FrameTransform.json");
    pub const RAW_IMAGE: &str = include_str!("foxglove_schemas/RawImage.json");
}

/// Subsampling of the depth view (every `DEPTH_VIEW_STEP`-th pixel and row).
const DEPTH_VIEW_STEP: usize = 4;

fn stamp(t_ns: u64) -> Value {
    json!({"sec": t_ns / 1_000_000_000, "nsec": t_ns % 1_000_000_000})
}
fn yaw(theta: f32) -> Value {
    let h = 0.5 * f64::from(theta);
    json!({"x": 0.0, "y": 0.0, "z": h.sin(), "w": h.cos()})
}
fn pose(x: f32, y: f32, z: f32, theta: f32) -> Value {
    json!({"position": {"x": x, "y": y, "z": z}, "orientation": yaw(theta)})
}
fn color(r: f32, g: f32, b: f32, a: f32) -> Value {
    json!({"r": r, "g": g, "b": b, "a": a})
}
/// A colour per group label (a fixed palette, cycled).
fn group_color(label: u32) -> Value {
    const P: [(f32, f32, f32); 8] = [
        (0.12, 0.47, 0.71),
        (1.0, 0.5, 0.05),
        (0.17, 0.63, 0.17),
        (0.84, 0.15, 0.16),
        (0.58, 0.4, 0.74),
        (0.55, 0.34, 0.29),
        (0.89, 0.47, 0.76),
        (0.09, 0.75, 0.81),
    ];
    let (r, g, b) = P[label as usize % P.len()];
    color(r, g, b, 1.0)
}
fn entity(t_ns: u64, frame: &str, id: &str) -> Value {
    json!({
        "timestamp": stamp(t_ns), "frame_id": frame, "id": id, "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": false, "metadata": [], "arrows": [], "cubes": [], "spheres": [], "cylinders": [],
        "lines": [], "triangles": [], "texts": [], "models": []
    })
}
fn line_loop(points: &[(f32, f32)], c: Value, thickness: f32) -> Value {
    let mut pts: Vec<Value> = points.iter().map(|&(x, y)| json!({"x": x, "y": y, "z": 0.02})).collect();
    if let Some(first) = pts.first().cloned() {
        pts.push(first);
    }
    json!({
        "type": 0, "pose": pose(0.0, 0.0, 0.0, 0.0), "thickness": thickness, "scale_invariant": false,
        "points": pts, "color": c, "colors": [], "indices": []
    })
}

/// Convex hull (monotone chain), counter-clockwise.
fn hull(mut p: Vec<(f32, f32)>) -> Vec<(f32, f32)> {
    p.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross =
        |o: (f32, f32), a: (f32, f32), b: (f32, f32)| (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0);
    let mut h: Vec<(f32, f32)> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = h.len();
        let it: Box<dyn Iterator<Item = &(f32, f32)>> =
            if pass == 0 { Box::new(p.iter()) } else { Box::new(p.iter().rev()) };
        for &q in it {
            while h.len() >= start + 2 && cross(h[h.len() - 2], h[h.len() - 1], q) <= 0.0 {
                h.pop();
            }
            h.push(q);
        }
        h.pop();
    }
    h
}

struct Channels {
    scan: ExtraChannel,
    scene: ExtraChannel,
    tf: ExtraChannel,
    depth: ExtraChannel,
}

/// Records a run: raw topics, run metadata and Foxglove channels.
pub struct RunRecorder {
    rec: Recorder<BufWriter<File>>,
    ch: Channels,
    people: Stamped<People>,
    depth: Box<Stamped<DepthImage>>,
    foxglove_errors: u64,
}

impl std::fmt::Debug for RunRecorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunRecorder").field("rec", &self.rec).finish_non_exhaustive()
    }
}

impl RunRecorder {
    /// Creates `path` for the run described by `info` and writes the static scene (hall, goal, robot
    /// body, map -> odom).
    pub fn create(path: &Path, info: &RunInfo) -> anyhow::Result<Self> {
        let mut rec = Recorder::create(path, &topics::ALL, FLUSH_EVERY)
            .with_context(|| format!("creating recording {}", path.display()))?;
        rec.write_metadata(RUN_METADATA, info.to_metadata())?;
        let mut add = |topic: &str, name: &str, schema: &str| {
            rec.add_extra_channel(topic, name, "jsonschema", schema.as_bytes(), "json")
        };
        let ch = Channels {
            scan: add("/foxglove/scan", "foxglove.LaserScan", schema::LASER_SCAN)?,
            scene: add("/foxglove/scene", "foxglove.SceneUpdate", schema::SCENE_UPDATE)?,
            tf: add("/foxglove/tf", "foxglove.FrameTransform", schema::FRAME_TRANSFORM)?,
            depth: add("/foxglove/depth", "foxglove.RawImage", schema::RAW_IMAGE)?,
        };
        let depth = bytemuck::zeroed_box();
        let mut me = Self { rec, ch, people: Stamped::default(), depth, foxglove_errors: 0 };
        me.write_static(info)?;
        Ok(me)
    }

    fn write_json(&mut self, ch: ExtraChannel, t_ns: u64, v: &Value) -> anyhow::Result<()> {
        self.rec.write_extra(ch, t_ns, v.to_string().as_bytes())?;
        Ok(())
    }

    fn write_static(&mut self, info: &RunInfo) -> anyhow::Result<()> {
        let o = &info.observe;
        let s = o.start;
        let tf = json!({
            "timestamp": stamp(0), "parent_frame_id": "map", "child_frame_id": "odom",
            "translation": {"x": s.x, "y": s.y, "z": 0.0}, "rotation": yaw(s.theta)
        });
        self.write_json(self.ch.tf, 0, &tf)?;
        let w = &o.map;
        let mut hall = entity(0, "map", "hall");
        hall["lines"] = json!([line_loop(
            &[(w.x_min, w.y_min), (w.x_max, w.y_min), (w.x_max, w.y_max), (w.x_min, w.y_max)],
            color(0.3, 0.3, 0.3, 1.0),
            0.05
        )]);
        let mut goal = entity(0, "map", "goal");
        goal["spheres"] = json!([{
            "pose": pose(o.goal[0], o.goal[1], 0.1, 0.0), "size": {"x": 0.3, "y": 0.3, "z": 0.3},
            "color": color(0.1, 0.8, 0.2, 0.8)
        }]);
        let mut robot = entity(0, "base_link", "robot");
        robot["frame_locked"] = json!(true);
        robot["cylinders"] = json!([{
            "pose": pose(0.0, 0.0, 0.5, 0.0), "size": {"x": 0.5, "y": 0.5, "z": 1.0},
            "bottom_scale": 1.0, "top_scale": 1.0, "color": color(0.9, 0.9, 0.95, 0.9)
        }]);
        robot["arrows"] = json!([{
            "pose": pose(0.0, 0.0, 1.05, 0.0), "shaft_length": 0.35, "shaft_diameter": 0.05,
            "head_length": 0.15, "head_diameter": 0.12, "color": color(0.9, 0.2, 0.2, 1.0)
        }]);
        let scene = json!({"deletions": [], "entities": [hall, goal, robot]});
        self.write_json(self.ch.scene, 0, &scene)
    }

    fn foxglove(&mut self, topic: &TopicInfo, cycle: Cycle, bytes: &[u8]) -> anyhow::Result<()> {
        let t = cycle.t_ns;
        match topic.name {
            topics::SCAN => {
                let m = Stamped::<LidarScan>::from_bytes(bytes)?;
                let s = &m.payload;
                let n = s.ranges().len();
                let end = s.angle_min + s.angle_increment * n.saturating_sub(1) as f32;
                let v = json!({
                    "timestamp": stamp(t), "frame_id": "base_link", "pose": pose(0.0, 0.0, 0.3, 0.0),
                    "start_angle": s.angle_min, "end_angle": end, "ranges": s.ranges(), "intensities": []
                });
                self.write_json(self.ch.scan, t, &v)
            }
            topics::PEOPLE => {
                self.people = Stamped::<People>::from_bytes(bytes)?;
                Ok(())
            }
            topics::DEPTH => {
                self.depth.copy_from_bytes(bytes)?;
                let img = &self.depth.payload;
                let (w, h) = (img.width as usize, img.height as usize);
                let (vw, vh) = (w / DEPTH_VIEW_STEP, h / DEPTH_VIEW_STEP);
                let mut data = Vec::with_capacity(2 * vw * vh);
                for v in 0..vh {
                    for u in 0..vw {
                        let d = img.depth_mm.get(v * DEPTH_VIEW_STEP * w + u * DEPTH_VIEW_STEP).copied();
                        data.extend_from_slice(&d.unwrap_or(0).to_le_bytes());
                    }
                }
                let v = json!({
                    "timestamp": stamp(t), "frame_id": "camera", "width": vw, "height": vh,
                    "encoding": "16UC1", "step": 2 * vw,
                    "data": base64::engine::general_purpose::STANDARD.encode(&data)
                });
                self.write_json(self.ch.depth, t, &v)
            }
            topics::GROUPS => {
                let g = Stamped::<Groups>::from_bytes(bytes)?;
                let people = self.people.payload.as_slice();
                let labels = g.payload.labels();
                let label = |i: usize| if labels.len() == people.len() { labels[i] } else { 0 };
                let mut e = entity(t, "base_link", "people");
                e["cylinders"] = Value::Array(
                    people
                        .iter()
                        .enumerate()
                        .map(|(i, p)| {
                            json!({
                                "pose": pose(p.x, p.y, 0.85, 0.0), "size": {"x": 0.5, "y": 0.5, "z": 1.7},
                                "bottom_scale": 1.0, "top_scale": 0.8, "color": group_color(label(i))
                            })
                        })
                        .collect(),
                );
                e["arrows"] = Value::Array(
                    people
                        .iter()
                        .map(|p| {
                            json!({
                                "pose": pose(p.x, p.y, 1.75, p.theta), "shaft_length": 0.4, "shaft_diameter": 0.05,
                                "head_length": 0.15, "head_diameter": 0.12, "color": color(0.1, 0.1, 0.1, 1.0)
                            })
                        })
                        .collect(),
                );
                let mut hulls = Vec::new();
                if labels.len() == people.len() {
                    for gl in 0..g.payload.n_groups {
                        let pts: Vec<(f32, f32)> = people
                            .iter()
                            .zip(labels)
                            .filter(|(_, &l)| l == gl)
                            .map(|(p, _)| (p.x, p.y))
                            .collect();
                        if pts.len() >= 2 {
                            hulls.push(line_loop(&hull(pts), group_color(gl), 0.04));
                        }
                    }
                }
                e["lines"] = Value::Array(hulls);
                let v = json!({"deletions": [], "entities": [e]});
                self.write_json(self.ch.scene, t, &v)
            }
            topics::BASE_STATE => {
                let b = Stamped::<BaseState>::from_bytes(bytes)?;
                let v = json!({
                    "timestamp": stamp(t), "parent_frame_id": "odom", "child_frame_id": "base_link",
                    "translation": {"x": b.payload.x, "y": b.payload.y, "z": 0.0}, "rotation": yaw(b.payload.heading)
                });
                self.write_json(self.ch.tf, t, &v)
            }
            _ => Ok(()),
        }
    }

    /// Foxglove messages that could not be written (the raw record is unaffected).
    pub fn foxglove_errors(&self) -> u64 {
        self.foxglove_errors
    }
    /// Raw messages written.
    pub fn messages(&self) -> u64 {
        self.rec.messages()
    }

    /// Writes the summary and footer.
    pub fn finish(self) -> anyhow::Result<()> {
        use std::io::Write;
        let mut w = self.rec.finish()?;
        w.flush().context("flushing the recording")?;
        Ok(())
    }
}

impl MessageSink for RunRecorder {
    fn on_message(&mut self, topic: &TopicInfo, cycle: Cycle, bytes: &[u8]) -> Result<(), SinkError> {
        self.rec.on_message(topic, cycle, bytes)?;
        if self.foxglove(topic, cycle, bytes).is_err() {
            self.foxglove_errors += 1;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::{hull, schema};

    #[test]
    fn the_embedded_schemas_are_json_of_the_types_their_channels_name() {
        // The full check against the official schemas (fetched) is tools/tests/foxglove_schemas.rs.
        for (text, title) in [
            (schema::LASER_SCAN, "foxglove.LaserScan"),
            (schema::SCENE_UPDATE, "foxglove.SceneUpdate"),
            (schema::FRAME_TRANSFORM, "foxglove.FrameTransform"),
            (schema::RAW_IMAGE, "foxglove.RawImage"),
        ] {
            let v: serde_json::Value = serde_json::from_str(text).unwrap();
            assert_eq!(v["title"], title);
            assert!(v["required"].as_array().is_some_and(|r| !r.is_empty()), "{title}");
        }
    }

    #[test]
    fn hull_of_a_square_with_a_centre_point_is_the_square() {
        let h = hull(vec![(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.5, 0.5)]);
        assert_eq!(h.len(), 4);
        assert!(!h.contains(&(0.5, 0.5)));
        assert_eq!(hull(vec![(0.0, 0.0), (1.0, 1.0)]).len(), 2);
    }
}
