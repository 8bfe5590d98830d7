//! The robot configuration: `sang-robot --config robot.toml`. One TOML file says what the robot is
//! (its base: bus, node ids, the DCF each drive boots from, wheel geometry and limits, timeouts), where
//! its sensor data comes from, how it sees people and groups, and which model files it runs. The
//! schema, every key and its default, is `docs/robot_config.md`; `robot.toml` at the repository's
//! root is the simulated robot (every value the default, so a run with it is a run without it).
//!
//! The file is the base and the command line overrides it: `sang-robot --config robot.toml --seed 3`
//! runs the file's robot on episode 3. Paths in the file are relative to the file's folder.
//!
//! Loading is start-up work (it allocates; nothing here runs in a cycle). Every wrong value and
//! every unknown key is an error that names the key by its path (`base.wheel_radius_m: expected a
//! positive number, got -1`, `base.left.nod: unknown key`), all of them at once; the DCF files are
//! read and checked against the master's PDO layout while loading, so a robot whose configuration
//! loads has drives the master can boot from their files.

use std::path::{Path, PathBuf};
use std::time::Duration;

use sang_drivers::can::boot::BootTimeouts;
use sang_drivers::can::eds::{DeviceConfig, Eds};
use sang_drivers::can::master::ConfigError as BaseConfigError;
use sang_drivers::can::{BaseConfig, BaseDriver};
use toml::{Table, Value};

use crate::graph::PeopleSource;
use crate::robot::GroupsMethod;

/// A configuration that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: {error}")]
    Io {
        /// The file.
        file: String,
        /// Why.
        error: String,
    },
    /// Not TOML.
    #[error("{file}: not TOML: {error}")]
    Syntax {
        /// The file.
        file: String,
        /// The parser's message (line and column).
        error: String,
    },
    /// Wrong or unknown keys, each named by its path.
    #[error("{file}: {}", .errors.join(&format!("\n{file}: ")))]
    Keys {
        /// The file.
        file: String,
        /// One message per key: `path: what is wrong`.
        errors: Vec<String>,
    },
}

/// Where the base's CANopen master talks to its drives (`base.bus`).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum BaseBus {
    /// `"sim"`: two simulated drives on an in-memory bus in the same process as the master.
    #[default]
    Sim,
    /// `"ipc"`: the simulated drives in their own process behind a shared-memory CAN bus (the
    /// multi-process run's `drives` node; implies `--multiprocess --ipc-can`).
    Ipc,
    /// Any other name: a Linux SocketCAN interface (`can0`, `vcan0`) with real drives on it (a
    /// build with `--features socketcan`).
    SocketCan(String),
}

impl BaseBus {
    /// The name as `base.bus` writes it.
    pub fn name(&self) -> &str {
        match self {
            Self::Sim => "sim",
            Self::Ipc => "ipc",
            Self::SocketCan(iface) => iface,
        }
    }
}

/// The model files of a run (`[models]`); `None` is the shipped model built into the binary (see
/// [`crate::robot::resolve_policy`] for the policy's search).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Models {
    /// SANG (or Do et al.) policy weights, safetensors.
    pub policy: Option<PathBuf>,
    /// The person detector, ONNX.
    pub detector: Option<PathBuf>,
    /// The orientation network, ONNX.
    pub orientation: Option<PathBuf>,
}

/// A robot: what `robot.toml` says, every key not in the file at its default.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotConfig {
    /// The file it was read from (`None`: the built-in defaults).
    pub file: Option<PathBuf>,
    /// `base.bus`.
    pub bus: BaseBus,
    /// Node ids, geometry, limits and timeouts of the base.
    pub base: BaseConfig,
    /// The DCF each drive boots from (left, right); `None`: the built-in DCF of the simulated
    /// drive (`drivers/eds/sang_base_drive.dcf`).
    pub dcf: [Option<PathBuf>; 2],
    /// `sensors.scenario`: the built-in simulated scenario.
    pub scenario: String,
    /// `sensors.seed`: the episode seed.
    pub seed: u64,
    /// `perception.people`.
    pub people: PeopleSource,
    /// `perception.groups`.
    pub groups: GroupsMethod,
    /// `[models]`.
    pub models: Models,
}

impl Default for RobotConfig {
    /// The simulated robot, as `sang-robot` runs without a configuration.
    fn default() -> Self {
        Self {
            file: None,
            bus: BaseBus::Sim,
            base: BaseConfig::default(),
            dcf: [None, None],
            scenario: "synthetic".into(),
            seed: 0,
            people: PeopleSource::Camera,
            groups: GroupsMethod::Igrowl,
            models: Models::default(),
        }
    }
}

/// The sides of the base as `[base.left]` and `[base.right]` name them.
const SIDES: [&str; 2] = ["left", "right"];

impl RobotConfig {
    /// Reads and checks the file at `path`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| ConfigError::Io { file: file.clone(), error: e.to_string() })?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let mut cfg = Self::parse(&text, dir).map_err(|e| e.in_file(&file))?;
        cfg.file = Some(path.to_path_buf());
        Ok(cfg)
    }

    /// Parses and checks configuration text; relative paths are taken from `dir`. Errors name the
    /// file as `<text>`.
    pub fn parse(text: &str, dir: &Path) -> Result<Self, ConfigError> {
        let table: Table = text.parse().map_err(|e: toml::de::Error| ConfigError::Syntax {
            file: "<text>".into(),
            error: e.to_string(),
        })?;
        let mut r = Reader { errors: Vec::new(), dir };
        let cfg = r.robot(table);
        if r.errors.is_empty() {
            // Only a configuration without key errors gets this far, so what the master says about
            // it is about the combination of keys.
            if let Err((key, e)) = cfg.base_driver_at() {
                r.errors.push(format!("{key}: {e}"));
            }
        }
        if r.errors.is_empty() {
            Ok(cfg)
        } else {
            Err(ConfigError::Keys { file: "<text>".into(), errors: r.errors })
        }
    }

    /// The base's CANopen master: each drive booted from its DCF (or the built-in one).
    pub fn base_driver(&self) -> Result<BaseDriver, ConfigError> {
        let file = self.file.as_ref().map_or_else(|| "<defaults>".into(), |p| p.display().to_string());
        self.base_driver_at()
            .map_err(|(key, e)| ConfigError::Keys { file, errors: vec![format!("{key}: {e}")] })
    }

    /// [`RobotConfig::base_driver`], with the key an error is about.
    fn base_driver_at(&self) -> Result<BaseDriver, (String, String)> {
        let node = [self.base.left_node, self.base.right_node];
        let device = |i: usize| {
            let key = format!("base.{}.dcf", SIDES[i]);
            match &self.dcf[i] {
                Some(path) => Eds::load(path)
                    .and_then(|eds| DeviceConfig::from_dcf(&eds, node[i]))
                    .map_err(|e| (key, format!("{}: {e}", path.display()))),
                None => DeviceConfig::sim_drive(node[i]).map_err(|e| (key, e.to_string())),
            }
        };
        let (l, r) = (device(0)?, device(1)?);
        BaseDriver::with_devices(self.base, [l, r]).map_err(|e| match e {
            BaseConfigError::Description { node: n, .. } | BaseConfigError::Layout { node: n, .. } => {
                let side = if n == self.base.left_node { "left" } else { "right" };
                let file = self.dcf[usize::from(side == "right")]
                    .as_ref()
                    .map_or_else(|| "the built-in DCF".into(), |p| p.display().to_string());
                (format!("base.{side}.dcf"), format!("{file}: {e}"))
            }
            other => ("base".into(), other.to_string()),
        })
    }
}

impl ConfigError {
    fn in_file(self, file: &str) -> Self {
        match self {
            Self::Syntax { error, .. } => Self::Syntax { file: file.into(), error },
            Self::Keys { errors, .. } => Self::Keys { file: file.into(), errors },
            Self::Io { error, .. } => Self::Io { file: file.into(), error },
        }
    }
}

/// A TOML value as an error message shows it.
fn shown(v: &Value) -> String {
    match v {
        Value::String(s) => format!("{s:?}"),
        Value::Integer(i) => i.to_string(),
        Value::Float(f) => f.to_string(),
        Value::Boolean(b) => b.to_string(),
        Value::Datetime(d) => format!("the date {d}"),
        Value::Array(_) => "an array".into(),
        Value::Table(_) => "a table".into(),
    }
}

/// Reads tables key by key, collecting one message per wrong or unknown key.
struct Reader<'a> {
    errors: Vec<String>,
    dir: &'a Path,
}

/// One table being read: what is left of it and its path.
struct Section {
    table: Table,
    path: String,
}

impl Section {
    fn key(&self, k: &str) -> String {
        if self.path.is_empty() {
            k.to_owned()
        } else {
            format!("{}.{k}", self.path)
        }
    }
}

impl Reader<'_> {
    fn wrong(&mut self, key: String, what: impl std::fmt::Display) {
        self.errors.push(format!("{key}: {what}"));
    }

    /// Every key left in `s` is unknown.
    fn finish(&mut self, s: Section, known: &[&str]) {
        for k in s.table.keys() {
            let key = s.key(k);
            self.wrong(key, format_args!("unknown key (known here: {})", known.join(", ")));
        }
    }

    /// The sub-table `k` of `s` (empty if absent).
    fn section(&mut self, s: &mut Section, k: &str) -> Section {
        let path = s.key(k);
        match s.table.remove(k) {
            None => Section { table: Table::new(), path },
            Some(Value::Table(table)) => Section { table, path },
            Some(v) => {
                self.wrong(path.clone(), format_args!("expected a table ([{path}]), got {}", shown(&v)));
                Section { table: Table::new(), path }
            }
        }
    }

    /// Key `k` parsed by `parse` (which says what it expected), or `default` if absent or wrong.
    fn value<T>(
        &mut self,
        s: &mut Section,
        k: &str,
        default: T,
        parse: impl FnOnce(&Value) -> Result<T, String>,
    ) -> T {
        let Some(v) = s.table.remove(k) else { return default };
        match parse(&v) {
            Ok(x) => x,
            Err(expected) => {
                self.wrong(s.key(k), format_args!("expected {expected}, got {}", shown(&v)));
                default
            }
        }
    }

    fn positive(&mut self, s: &mut Section, k: &str, default: f32) -> f32 {
        self.value(s, k, default, |v| {
            let x = match v {
                Value::Float(f) => *f,
                Value::Integer(i) => *i as f64,
                _ => f64::NAN,
            };
            if x.is_finite() && x > 0.0 && x <= f64::from(f32::MAX) {
                Ok(x as f32)
            } else {
                Err("a positive number".into())
            }
        })
    }

    fn integer(&mut self, s: &mut Section, k: &str, default: u64, lo: u64, hi: u64) -> u64 {
        self.value(s, k, default, |v| match v {
            Value::Integer(i) if (i128::from(lo)..=i128::from(hi)).contains(&i128::from(*i)) => Ok(*i as u64),
            _ => Err(format!("an integer from {lo} to {hi}")),
        })
    }

    fn boolean(&mut self, s: &mut Section, k: &str, default: bool) -> bool {
        self.value(s, k, default, |v| v.as_bool().ok_or_else(|| "true or false".into()))
    }

    fn choice<T>(
        &mut self,
        s: &mut Section,
        k: &str,
        default: T,
        parse: impl FnOnce(&str) -> Result<T, crate::Error>,
    ) -> T {
        self.value(s, k, default, |v| match v {
            Value::String(name) => parse(name).map_err(|e| match e {
                crate::Error::UnknownName { choices, .. } => format!("one of {choices}"),
            }),
            _ => Err("a string".into()),
        })
    }

    /// A file that must exist, relative to the configuration's folder.
    fn file(&mut self, s: &mut Section, k: &str) -> Option<PathBuf> {
        let dir = self.dir;
        let path = self.value(s, k, None, |v| match v {
            Value::String(p) if !p.is_empty() => Ok(Some(dir.join(p))),
            _ => Err("a file name".into()),
        })?;
        if path.is_file() {
            Some(path)
        } else {
            self.wrong(s.key(k), format_args!("{}: no such file", path.display()));
            None
        }
    }

    fn robot(&mut self, table: Table) -> RobotConfig {
        let d = RobotConfig::default();
        let mut top = Section { table, path: String::new() };
        let mut base = self.section(&mut top, "base");
        let bus = self.value(&mut base, "bus", BaseBus::Sim, |v| match v.as_str() {
            Some("sim") => Ok(BaseBus::Sim),
            Some("ipc") => Ok(BaseBus::Ipc),
            Some(iface) => socketcan_interface(iface).map(BaseBus::SocketCan),
            None => Err("\"sim\", \"ipc\" or a SocketCAN interface name".into()),
        });
        let b = d.base;
        let mut cfg = BaseConfig {
            wheel_radius_m: self.positive(&mut base, "wheel_radius_m", b.wheel_radius_m),
            track_width_m: self.positive(&mut base, "track_width_m", b.track_width_m),
            gear_ratio: self.positive(&mut base, "gear_ratio", b.gear_ratio),
            counts_per_rev: self.integer(
                &mut base,
                "counts_per_rev",
                b.counts_per_rev.into(),
                1,
                u32::MAX.into(),
            ) as u32,
            max_wheel_speed_mps: self.positive(&mut base, "max_wheel_speed_mps", b.max_wheel_speed_mps),
            ..b
        };
        let mut dcf = [None, None];
        for (i, side) in SIDES.iter().enumerate() {
            let mut s = self.section(&mut base, side);
            let default_node = if i == 0 { b.left_node } else { b.right_node };
            let node = self.integer(&mut s, "node", default_node.into(), 1, 127) as u8;
            let invert = self.boolean(&mut s, "invert", false);
            dcf[i] = self.file(&mut s, "dcf");
            self.finish(s, &["node", "dcf", "invert"]);
            if i == 0 {
                (cfg.left_node, cfg.invert_left) = (node, invert);
            } else {
                (cfg.right_node, cfg.invert_right) = (node, invert);
            }
        }
        if cfg.left_node == cfg.right_node {
            self.wrong(
                "base.right.node".into(),
                format_args!(
                    "node {} is base.left.node's too: the drives need node ids of their own",
                    cfg.left_node
                ),
            );
        }
        let mut t = self.section(&mut base, "timeouts");
        let ms = |r: &mut Self, t: &mut Section, k: &str, d: Duration| {
            Duration::from_millis(r.integer(t, k, d.as_millis() as u64, 1, 60_000))
        };
        cfg.command_timeout = ms(self, &mut t, "command_ms", b.command_timeout);
        cfg.heartbeat_timeout = ms(self, &mut t, "heartbeat_ms", b.heartbeat_timeout);
        cfg.boot = BootTimeouts {
            boot_up_cycles: self.integer(&mut t, "boot_up_cycles", b.boot.boot_up_cycles.into(), 1, 1000)
                as u32,
            sdo_cycles: self.integer(&mut t, "sdo_cycles", b.boot.sdo_cycles.into(), 1, 100) as u32,
        };
        self.finish(t, &["command_ms", "heartbeat_ms", "boot_up_cycles", "sdo_cycles"]);
        self.finish(
            base,
            &[
                "bus",
                "wheel_radius_m",
                "track_width_m",
                "gear_ratio",
                "counts_per_rev",
                "max_wheel_speed_mps",
                "left",
                "right",
                "timeouts",
            ],
        );

        let mut s = self.section(&mut top, "sensors");
        self.value(&mut s, "source", (), |v| match v.as_str() {
            Some("sim") => Ok(()),
            _ => Err("\"sim\" (the built-in simulator; the only sensor source this build has)".into()),
        });
        let scenario = self.value(&mut s, "scenario", d.scenario.clone(), |v| {
            let names: Vec<&str> = crate::robot::SCENARIOS.iter().map(|s| s.name).collect();
            match v.as_str() {
                Some(n) if names.contains(&n) => Ok(n.to_owned()),
                _ => Err(format!("one of {}", names.join(", "))),
            }
        });
        let seed = self.integer(&mut s, "seed", d.seed, 0, u64::MAX >> 1);
        self.finish(s, &["source", "scenario", "seed"]);

        let mut p = self.section(&mut top, "perception");
        let people = self.choice(&mut p, "people", d.people, PeopleSource::parse);
        let groups = self.choice(&mut p, "groups", d.groups, GroupsMethod::parse);
        self.finish(p, &["people", "groups"]);

        let mut m = self.section(&mut top, "models");
        let models = Models {
            policy: self.file(&mut m, "policy"),
            detector: self.file(&mut m, "detector"),
            orientation: self.file(&mut m, "orientation"),
        };
        self.finish(m, &["policy", "detector", "orientation"]);
        self.finish(top, &["base", "sensors", "perception", "models"]);
        RobotConfig { file: None, bus, base: cfg, dcf, scenario, seed, people, groups, models }
    }
}

/// `iface` as a SocketCAN interface name, if this build can open one.
fn socketcan_interface(iface: &str) -> Result<String, String> {
    let valid = !iface.is_empty()
        && iface.len() < 16
        && iface.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.');
    if !valid {
        return Err(
            "\"sim\", \"ipc\" or a SocketCAN interface name (at most 15 letters, digits, '-', '_', '.')"
                .into(),
        );
    }
    if cfg!(feature = "socketcan") {
        Ok(iface.to_owned())
    } else {
        Err("\"sim\" or \"ipc\" (a SocketCAN interface needs a build of sang-stack with --features socketcan)"
            .into())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<RobotConfig, ConfigError> {
        RobotConfig::parse(text, Path::new(env!("CARGO_MANIFEST_DIR")))
    }

    fn errors(text: &str) -> Vec<String> {
        match parse(text) {
            Err(ConfigError::Keys { errors, .. }) => errors,
            other => panic!("expected key errors, got {other:?}"),
        }
    }

    #[test]
    fn an_empty_file_is_the_default_robot_and_the_shipped_example_is_too() {
        assert_eq!(parse("").unwrap(), RobotConfig::default());
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robot.toml");
        let cfg = RobotConfig::load(&shipped).unwrap();
        assert_eq!(RobotConfig { file: None, ..cfg }, RobotConfig::default());
    }

    #[test]
    fn every_key_is_read() {
        let cfg = parse(
            r#"
            [base]
            bus = "ipc"
            wheel_radius_m = 0.08
            track_width_m = 1
            gear_ratio = 15.5
            counts_per_rev = 2048
            max_wheel_speed_mps = 1.2
            [base.left]
            node = 5
            invert = true
            dcf = "../../drivers/eds/sang_base_drive.dcf"
            [base.right]
            node = 6
            [base.timeouts]
            command_ms = 200
            heartbeat_ms = 60
            boot_up_cycles = 30
            sdo_cycles = 4
            [sensors]
            source = "sim"
            scenario = "synthetic-cpp"
            seed = 7
            [perception]
            people = "ground-truth"
            groups = "ahc"
            [models]
            policy = "../../models/sang-salsa-cpp.safetensors"
            "#,
        )
        .unwrap();
        assert_eq!(cfg.bus, BaseBus::Ipc);
        let b = cfg.base;
        assert_eq!((b.wheel_radius_m, b.track_width_m, b.gear_ratio), (0.08, 1.0, 15.5));
        assert_eq!((b.counts_per_rev, b.max_wheel_speed_mps), (2048, 1.2));
        assert_eq!((b.left_node, b.right_node, b.invert_left, b.invert_right), (5, 6, true, false));
        assert_eq!(
            (b.command_timeout, b.heartbeat_timeout),
            (Duration::from_millis(200), Duration::from_millis(60))
        );
        assert_eq!((b.boot.boot_up_cycles, b.boot.sdo_cycles), (30, 4));
        assert!(
            cfg.dcf[0].as_ref().is_some_and(|p| p.ends_with("sang_base_drive.dcf")) && cfg.dcf[1].is_none()
        );
        assert_eq!((cfg.scenario.as_str(), cfg.seed), ("synthetic-cpp", 7));
        assert_eq!((cfg.people, cfg.groups), (PeopleSource::GroundTruth, GroupsMethod::Ahc));
        assert!(cfg.models.policy.is_some() && cfg.models.detector.is_none());
        let driver = cfg.base_driver().unwrap();
        assert_eq!(driver.config().left_node, 5);
    }

    #[test]
    fn a_wrong_value_names_its_key_what_was_expected_and_what_it_got() {
        assert_eq!(
            errors("[base]\nwheel_radius_m = -1"),
            ["base.wheel_radius_m: expected a positive number, got -1"]
        );
        assert_eq!(
            errors("[base.left]\nnode = 128\n[base.timeouts]\nsdo_cycles = \"3\""),
            [
                "base.left.node: expected an integer from 1 to 127, got 128",
                "base.timeouts.sdo_cycles: expected an integer from 1 to 100, got \"3\"",
            ]
        );
        assert_eq!(
            errors("[perception]\ngroups = \"kmeans\""),
            ["perception.groups: expected one of ahc, growl, igrowl, got \"kmeans\""]
        );
        assert_eq!(
            errors("[sensors]\nscenario = \"mall\""),
            ["sensors.scenario: expected one of synthetic, synthetic-cpp, got \"mall\""]
        );
        assert_eq!(errors("base = 3"), ["base: expected a table ([base]), got 3"]);
        let e = errors("[base.right]\nnode = 1");
        assert!(e[0].starts_with("base.right.node: node 1 is base.left.node's too"), "{e:?}");
        let e = errors("[models]\npolicy = \"no/such.safetensors\"");
        assert!(
            e[0].starts_with("models.policy: ") && e[0].ends_with("no/such.safetensors: no such file"),
            "{e:?}"
        );
    }

    #[test]
    fn an_unknown_key_is_an_error_that_names_it_with_its_path() {
        assert_eq!(
            errors("[base]\nwheel_radius = 0.1\n[base.left]\nnod = 1\n[camera]\nfps = 30"),
            [
                "base.left.nod: unknown key (known here: node, dcf, invert)",
                "base.wheel_radius: unknown key (known here: bus, wheel_radius_m, track_width_m, gear_ratio, \
                 counts_per_rev, max_wheel_speed_mps, left, right, timeouts)",
                "camera: unknown key (known here: base, sensors, perception, models)",
            ]
        );
    }

    #[test]
    fn a_bus_is_sim_ipc_or_a_socketcan_interface_if_the_build_has_socketcan() {
        assert_eq!(parse("[base]\nbus = \"sim\"").unwrap().bus, BaseBus::Sim);
        let can0 = parse("[base]\nbus = \"can0\"");
        if cfg!(feature = "socketcan") {
            assert_eq!(can0.unwrap().bus, BaseBus::SocketCan("can0".into()));
        } else {
            let e = format!("{}", can0.unwrap_err());
            assert!(
                e.contains("base.bus: expected \"sim\" or \"ipc\"") && e.contains("--features socketcan"),
                "{e}"
            );
        }
        let e = errors("[base]\nbus = \"can 0\"");
        assert!(
            e[0].starts_with("base.bus: expected \"sim\", \"ipc\" or a SocketCAN interface name"),
            "{e:?}"
        );
    }

    #[test]
    fn a_dcf_the_master_cannot_boot_from_is_an_error_of_its_key() {
        let dir = tempfile::tempdir().unwrap();
        let dcf = dir.path().join("drive.dcf");
        // The heartbeat the built-in DCF configures (20 ms) is not below a 10 ms consumer timeout.
        std::fs::write(&dcf, sang_drivers::can::eds::BASE_DRIVE_DCF).unwrap();
        let e = RobotConfig::parse(
            "[base.right]\ndcf = \"drive.dcf\"\n[base.timeouts]\nheartbeat_ms = 10",
            dir.path(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("base.left.dcf: the built-in DCF: node 1: device description: 0x1017"), "{e}");
        std::fs::write(&dcf, "[FileInfo]\nFileName=drive.dcf\n").unwrap();
        let e = RobotConfig::parse("[base.right]\ndcf = \"drive.dcf\"", dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("base.right.dcf: ") && e.contains("drive.dcf: the description has no device type"),
            "{e}"
        );
    }

    #[test]
    fn not_toml_is_a_syntax_error_with_its_line() {
        let e = RobotConfig::parse("[base\nbus = 1", Path::new(".")).unwrap_err();
        assert!(matches!(e, ConfigError::Syntax { .. }), "{e:?}");
        assert!(e.to_string().contains("line 1"), "{e}");
    }
}
