//! Device descriptions: EDS / DCF files (CiA 306, INI syntax) read with `rust-ini`, and the boot-up
//! configuration a DCF gives for one drive ([`DeviceConfig`]).
//!
//! [`Eds::parse`] reads any EDS or DCF into its objects (index, sub-index, name, data type, access,
//! PDO mapping, `DefaultValue`, `ParameterValue`); it allocates and runs at start-up only.
//! [`DeviceConfig::from_dcf`] turns it into what the master does at boot, in fixed capacity:
//!
//! - the device type it expects in 0x1000 (`ParameterValue`, else `DefaultValue`; its profile must
//!   be 402) and the identity in 0x1018 (`[DeviceInfo] VendorNumber` / `ProductNumber`, else
//!   0x1018sub1/sub2; 0 or absent means "not checked");
//! - the SDO writes: every writable object that carries a `ParameterValue`, in this order: the
//!   communication objects below 0x1400 (e.g. 0x1017 heartbeat producer time); then each PDO whose
//!   COB-ID (sub 1 of 0x1400-0x15FF, 0x1800-0x19FF) is configured, as CiA 301 requires: COB-ID with
//!   bit 31 set (invalid), the other communication parameters, mapping sub 0 = 0, the entries,
//!   mapping sub 0 = count, then the COB-ID as the file gives it; then everything from 0x1A00 up
//!   that is not a PDO mapping (e.g. 0x6060 modes of operation).
//!
//! Values follow CiA 306: decimal, `0x` hexadecimal, a leading `0` octal, and `$NODEID` sums such
//! as `$NODEID+0x180`, resolved for the node the file is used for, so one DCF serves both drives.

use std::path::Path;

use thiserror::Error;

/// SDO writes one drive's boot may make.
pub const MAX_WRITES: usize = 64;

/// A description that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum EdsError {
    /// The file could not be read.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: String,
        /// The error.
        error: String,
    },
    /// Not INI syntax.
    #[error("not an EDS/DCF (INI) file: {0}")]
    Syntax(String),
    /// A value that is not a number (or not a valid `$NODEID` expression).
    #[error("[{section}] {key}={value}: not a number")]
    BadValue {
        /// Section.
        section: String,
        /// Key.
        key: String,
        /// Value.
        value: String,
    },
    /// A required object is missing.
    #[error("the description has no {0}")]
    Missing(&'static str),
    /// A configured value of a type the boot cannot write (strings, more than 4 bytes).
    #[error(
        "[{section}] ParameterValue of data type {dtype:#06x}: only 1-4 byte numbers are configured at boot"
    )]
    UnsupportedType {
        /// Section.
        section: String,
        /// Data type.
        dtype: u16,
    },
    /// More writes than [`MAX_WRITES`].
    #[error("the description configures more than {MAX_WRITES} objects")]
    TooManyWrites,
    /// A PDO mapping configured without its PDO's COB-ID.
    #[error("mapping {map:#06x} is configured but its PDO's COB-ID ({comm:#06x}sub1) is not")]
    MappingWithoutCobId {
        /// The mapping object.
        map: u16,
        /// The communication object.
        comm: u16,
    },
}

/// One object (index, sub-index) of a description.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EdsObject {
    /// Index.
    pub index: u16,
    /// Sub-index (0 for a variable).
    pub sub: u8,
    /// `ParameterName`.
    pub name: String,
    /// `DataType` (CiA 301 code), 0 if absent.
    pub data_type: u16,
    /// `AccessType`, lower case.
    pub access: String,
    /// `PDOMapping` is 1.
    pub pdo_mapping: bool,
    /// `DefaultValue`, as written.
    pub default: Option<String>,
    /// `ParameterValue` (DCF), as written.
    pub parameter: Option<String>,
}

impl EdsObject {
    /// May this object be written over SDO?
    pub fn writable(&self) -> bool {
        matches!(self.access.as_str(), "rw" | "wo" | "rww" | "rwr")
    }
    /// Size of the data type in bytes; `None` for strings and types the boot does not write.
    pub fn size(&self) -> Option<usize> {
        Some(match self.data_type {
            0x0001 | 0x0002 | 0x0005 => 1,
            0x0003 | 0x0006 => 2,
            0x0004 | 0x0007 | 0x0008 => 4,
            _ => return None,
        })
    }
}

/// A parsed EDS or DCF.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Eds {
    /// `[DeviceInfo] VendorNumber`.
    pub vendor_number: Option<String>,
    /// `[DeviceInfo] ProductNumber`.
    pub product_number: Option<String>,
    /// `[DeviceInfo] ProductName`.
    pub product_name: String,
    /// Every object with a section of its own (variables and sub-indices; the header sections of
    /// records and arrays are not listed), in index, sub-index order.
    pub objects: Vec<EdsObject>,
}

/// Parses a number as CiA 306 writes it, with `$NODEID` replaced by `node`.
pub fn parse_value(s: &str, node: u8) -> Option<u64> {
    let s = s.trim();
    let mut total: u64 = 0;
    for term in s.split('+') {
        let t = term.trim();
        let v = if t.eq_ignore_ascii_case("$NODEID") {
            u64::from(node)
        } else if let Some(h) = t.strip_prefix("0x").or_else(|| t.strip_prefix("0X")) {
            u64::from_str_radix(h, 16).ok()?
        } else if t.len() > 1 && t.starts_with('0') {
            u64::from_str_radix(&t[1..], 8).ok()?
        } else if let Some(n) = t.strip_prefix('-') {
            // Negative decimals (INTEGER defaults): two's complement in 64 bits.
            n.parse::<u64>().ok()?.wrapping_neg()
        } else {
            t.parse::<u64>().ok()?
        };
        total = total.wrapping_add(v);
    }
    Some(total)
}

/// `XXXX` or `XXXXsubY` (hex), lower-cased.
fn section_address(name: &str) -> Option<(u16, Option<u8>)> {
    let n = name.to_ascii_lowercase();
    let (idx, sub) = match n.split_once("sub") {
        Some((i, s)) => (i, Some(s)),
        None => (n.as_str(), None),
    };
    if idx.len() != 4 {
        return None;
    }
    let index = u16::from_str_radix(idx, 16).ok()?;
    let sub = match sub {
        Some(s) => Some(u8::from_str_radix(s, 16).ok()?),
        None => None,
    };
    Some((index, sub))
}

impl Eds {
    /// Reads and parses the file at `path`.
    pub fn load(path: &Path) -> Result<Self, EdsError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| EdsError::Io { path: path.display().to_string(), error: e.to_string() })?;
        Self::parse(&text)
    }

    /// Parses EDS/DCF text.
    pub fn parse(text: &str) -> Result<Self, EdsError> {
        let ini = ini::Ini::load_from_str(text).map_err(|e| EdsError::Syntax(e.to_string()))?;
        let mut eds = Eds::default();
        let mut records = std::collections::BTreeSet::new();
        for (name, props) in ini.iter() {
            let Some(name) = name else { continue };
            let get = |k: &str| props.get(k).map(|v| v.trim().to_owned());
            if name.eq_ignore_ascii_case("DeviceInfo") {
                eds.vendor_number = get("VendorNumber");
                eds.product_number = get("ProductNumber");
                eds.product_name = get("ProductName").unwrap_or_default();
                continue;
            }
            let Some((index, sub)) = section_address(name) else { continue };
            let object_type = get("ObjectType").and_then(|v| parse_value(&v, 0)).unwrap_or(7);
            if sub.is_none() && (object_type == 8 || object_type == 9) {
                records.insert(index);
                continue;
            }
            let data_type = match get("DataType") {
                Some(v) => parse_value(&v, 0).ok_or_else(|| EdsError::BadValue {
                    section: name.to_owned(),
                    key: "DataType".into(),
                    value: v.clone(),
                })? as u16,
                None => 0,
            };
            eds.objects.push(EdsObject {
                index,
                sub: sub.unwrap_or(0),
                name: get("ParameterName").unwrap_or_default(),
                data_type,
                access: get("AccessType").unwrap_or_default().to_ascii_lowercase(),
                pdo_mapping: get("PDOMapping").and_then(|v| parse_value(&v, 0)).unwrap_or(0) != 0,
                default: get("DefaultValue"),
                parameter: get("ParameterValue"),
            });
        }
        // A sub-section of something not declared a record is still an object; a variable
        // section that is really a record header (no ObjectType given) is dropped if it has subs.
        eds.objects.retain(|o| !(o.sub == 0 && o.data_type == 0 && records.contains(&o.index)));
        eds.objects.sort_by_key(|o| (o.index, o.sub));
        Ok(eds)
    }

    /// The object at `index:sub`.
    pub fn object(&self, index: u16, sub: u8) -> Option<&EdsObject> {
        self.objects.iter().find(|o| o.index == index && o.sub == sub)
    }

    /// The configured (`ParameterValue`) or else default value of `index:sub` for `node`.
    pub fn value(&self, index: u16, sub: u8, node: u8) -> Result<Option<u64>, EdsError> {
        let Some(o) = self.object(index, sub) else { return Ok(None) };
        let Some(v) = o.parameter.as_ref().or(o.default.as_ref()) else { return Ok(None) };
        parse_value(v, node).map(Some).ok_or_else(|| EdsError::BadValue {
            section: format!("{index:04X}sub{sub:X}"),
            key: "ParameterValue".into(),
            value: v.clone(),
        })
    }
}

/// One SDO write of the boot (1-4 bytes, little-endian).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SdoWrite {
    /// Index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// Length, 1..=4.
    pub len: u8,
    /// The value.
    pub value: u32,
}

impl SdoWrite {
    /// The bytes to download.
    pub fn bytes(&self) -> ([u8; 4], usize) {
        (self.value.to_le_bytes(), usize::from(self.len.clamp(1, 4)))
    }
}

/// What the master does to boot one drive, from its DCF (see the module docs). Fixed capacity.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeviceConfig {
    /// The device type 0x1000 the description gives (the boot checks the drive's profile is 402).
    pub device_type: u32,
    /// Vendor-ID the drive must report in 0x1018:01 (`None`: not checked).
    pub vendor_id: Option<u32>,
    /// Product code the drive must report in 0x1018:02 (`None`: not checked).
    pub product_code: Option<u32>,
    /// The SDO writes, in order.
    pub writes: heapless::Vec<SdoWrite, MAX_WRITES>,
}

/// The simulated drive's EDS (`drivers/eds/sang_sim_drive.eds`).
pub const SIM_DRIVE_EDS: &str = include_str!("../../eds/sang_sim_drive.eds");
/// The base's DCF for the simulated drive (`drivers/eds/sang_base_drive.dcf`), used for both nodes.
pub const BASE_DRIVE_DCF: &str = include_str!("../../eds/sang_base_drive.dcf");

impl DeviceConfig {
    /// The boot configuration of node `node` from a parsed DCF.
    pub fn from_dcf(eds: &Eds, node: u8) -> Result<Self, EdsError> {
        let device_type = eds.value(0x1000, 0, node)?.ok_or(EdsError::Missing("device type 0x1000"))? as u32;
        let num = |s: &Option<String>, what: &str| -> Result<Option<u32>, EdsError> {
            match s {
                None => Ok(None),
                Some(v) => {
                    parse_value(v, node).map(|x| Some(x as u32).filter(|&x| x != 0)).ok_or_else(|| {
                        EdsError::BadValue {
                            section: "DeviceInfo".into(),
                            key: what.into(),
                            value: v.clone(),
                        }
                    })
                }
            }
        };
        let vendor_id = match num(&eds.vendor_number, "VendorNumber")? {
            Some(v) => Some(v),
            None => eds.value(0x1018, 1, node)?.map(|v| v as u32).filter(|&v| v != 0),
        };
        let product_code = match num(&eds.product_number, "ProductNumber")? {
            Some(v) => Some(v),
            None => eds.value(0x1018, 2, node)?.map(|v| v as u32).filter(|&v| v != 0),
        };
        let mut cfg = Self { device_type, vendor_id, product_code, writes: heapless::Vec::new() };

        let configured: Vec<&EdsObject> =
            eds.objects.iter().filter(|o| o.parameter.is_some() && o.writable()).collect();
        let value_of = |o: &EdsObject| -> Result<SdoWrite, EdsError> {
            let section = format!("{:04X}sub{:X}", o.index, o.sub);
            let len =
                o.size().ok_or(EdsError::UnsupportedType { section: section.clone(), dtype: o.data_type })?;
            let raw = o.parameter.as_deref().unwrap_or("0");
            let v = parse_value(raw, node).ok_or_else(|| EdsError::BadValue {
                section,
                key: "ParameterValue".into(),
                value: raw.to_owned(),
            })?;
            Ok(SdoWrite { index: o.index, sub: o.sub, len: len as u8, value: v as u32 })
        };
        let is_comm = |i: u16| (0x1400..0x1600).contains(&i) || (0x1800..0x1A00).contains(&i);
        let is_map = |i: u16| (0x1600..0x1800).contains(&i) || (0x1A00..0x1C00).contains(&i);
        let push = |w: SdoWrite, cfg: &mut Self| cfg.writes.push(w).map_err(|_| EdsError::TooManyWrites);

        for o in configured.iter().filter(|o| o.index < 0x1400) {
            push(value_of(o)?, &mut cfg)?;
        }
        for map in configured.iter().filter(|o| is_map(o.index)).map(|o| o.index) {
            let comm = map - 0x200;
            if !configured.iter().any(|o| o.index == comm && o.sub == 1) {
                return Err(EdsError::MappingWithoutCobId { map, comm });
            }
        }
        let comms: std::collections::BTreeSet<u16> =
            configured.iter().filter(|o| is_comm(o.index) && o.sub == 1).map(|o| o.index).collect();
        for comm in comms {
            let Some(cob) = configured.iter().find(|o| o.index == comm && o.sub == 1) else { continue };
            let cob = value_of(cob)?;
            push(SdoWrite { value: cob.value | (1 << 31), ..cob }, &mut cfg)?;
            for o in configured.iter().filter(|o| o.index == comm && o.sub > 1) {
                push(value_of(o)?, &mut cfg)?;
            }
            let map = comm + 0x200;
            if let Some(count) = configured.iter().find(|o| o.index == map && o.sub == 0) {
                let count = value_of(count)?;
                push(SdoWrite { value: 0, ..count }, &mut cfg)?;
                for o in configured
                    .iter()
                    .filter(|o| o.index == map && o.sub > 0 && u32::from(o.sub) <= count.value)
                {
                    push(value_of(o)?, &mut cfg)?;
                }
                push(count, &mut cfg)?;
            }
            push(cob, &mut cfg)?;
        }
        for o in configured.iter().filter(|o| o.index >= 0x1A00 && !is_map(o.index)) {
            push(value_of(o)?, &mut cfg)?;
        }
        Ok(cfg)
    }

    /// Parses DCF `text` for node `node`.
    pub fn parse(text: &str, node: u8) -> Result<Self, EdsError> {
        Self::from_dcf(&Eds::parse(text)?, node)
    }

    /// The boot of the simulated drive on node `node` ([`BASE_DRIVE_DCF`]).
    pub fn sim_drive(node: u8) -> Result<Self, EdsError> {
        Self::parse(BASE_DRIVE_DCF, node)
    }

    /// The value the boot leaves in `index:sub` (its last write), if it writes it.
    pub fn final_value(&self, index: u16, sub: u8) -> Option<u32> {
        self.writes.iter().rev().find(|w| w.index == index && w.sub == sub).map(|w| w.value)
    }

    /// The PDO (communication index) whose final COB-ID is `cob` and valid, with its mapping and
    /// transmission type: `(comm index, transmission type, mapping entries)`.
    pub fn pdo_with_cob(&self, tpdo: bool, cob: u16) -> Option<(u16, Option<u32>, heapless::Vec<u32, 8>)> {
        let range = if tpdo { 0x1800..0x1A00u16 } else { 0x1400..0x1600u16 };
        for comm in range {
            let Some(v) = self.final_value(comm, 1) else { continue };
            if v & (1 << 31) != 0 || (v & 0x7FF) as u16 != cob {
                continue;
            }
            let map = comm + 0x200;
            let count = self.final_value(map, 0).unwrap_or(0).min(8);
            let mut entries = heapless::Vec::new();
            for s in 1..=count {
                let _ = entries.push(self.final_value(map, s as u8).unwrap_or(0));
            }
            return Some((comm, self.final_value(comm, 2), entries));
        }
        None
    }
}
