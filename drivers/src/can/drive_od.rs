//! The object dictionary of the simulated drive ([`super::SimDrive`]): CiA 301 communication objects
//! and the CiA 402 objects of profile velocity mode, with the rules a real drive enforces on them.
//!
//! The table [`OBJECTS`] is the dictionary's shape (index, sub-index, type, access, PDO mapping,
//! default value); `drivers/eds/sang_sim_drive.eds` describes the same dictionary for other tools,
//! and a test checks the two agree. Out of its box the drive produces no heartbeat (0x1017 = 0), its
//! RPDO1 maps the controlword alone, its TPDO1 the statusword alone (event-driven), and RPDO2/TPDO2
//! are disabled: a master that wants anything else must configure it over SDO, as with a real drive.
//!
//! Rules enforced on SDO writes (each refusal is the CiA 301 abort code a drive would send):
//! - read-only and constant objects: 0x06010002; unknown index 0x06020000, unknown sub-index
//!   0x06090011; wrong length 0x06070010;
//! - a PDO's COB-ID may change its identifier only while bit 31 (invalid) is set, and may not set
//!   bit 29 (29-bit identifiers): 0x06090030;
//! - a PDO's mapping may change only while the PDO is invalid (bit 31 of its COB-ID) and, for the
//!   entries, while sub-index 0 is 0: 0x08000022; an entry must name an existing object that may be
//!   mapped in that direction, with its own length: 0x06040041; sub-index 0 may not make the PDO
//!   longer than 64 bits: 0x06040042;
//! - 0x6060 modes of operation accepts 0 (no mode) and 3 (profile velocity) only: 0x06090030.

use super::sdo::{AbortCode, ObjectDictionary, SDO_MAX_LEN};

/// CANopen basic data types of the dictionary (CiA 301 table 44 codes in [`DataType::code`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DataType {
    /// INTEGER8.
    I8,
    /// INTEGER16.
    I16,
    /// INTEGER32.
    I32,
    /// UNSIGNED8.
    U8,
    /// UNSIGNED16.
    U16,
    /// UNSIGNED32.
    U32,
    /// VISIBLE_STRING.
    Str,
}

impl DataType {
    /// The CiA 301 data type index (as in an EDS's `DataType=`).
    pub fn code(self) -> u16 {
        match self {
            Self::I8 => 0x0002,
            Self::I16 => 0x0003,
            Self::I32 => 0x0004,
            Self::U8 => 0x0005,
            Self::U16 => 0x0006,
            Self::U32 => 0x0007,
            Self::Str => 0x0009,
        }
    }
    /// The type of a CiA 301 data type index.
    pub fn from_code(c: u16) -> Option<Self> {
        Some(match c {
            0x0002 => Self::I8,
            0x0003 => Self::I16,
            0x0004 => Self::I32,
            0x0005 => Self::U8,
            0x0006 => Self::U16,
            0x0007 => Self::U32,
            0x0009 => Self::Str,
            _ => return None,
        })
    }
    /// Size in bytes (0 for strings, whose length is the value's).
    pub fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 => 4,
            Self::Str => 0,
        }
    }
}

/// Access type (as in an EDS's `AccessType=`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Constant.
    Const,
    /// Read only (the device changes it).
    Ro,
    /// Read and write.
    Rw,
}

impl Access {
    /// The EDS spelling.
    pub fn eds(self) -> &'static str {
        match self {
            Self::Const => "const",
            Self::Ro => "ro",
            Self::Rw => "rw",
        }
    }
}

/// How an object may be mapped into PDOs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mapping {
    /// Not mappable.
    No,
    /// Into TPDOs (the drive sends it).
    Tpdo,
    /// Into RPDOs (the drive receives it).
    Rpdo,
}

/// Default value of an object; `NodeId(base)` is `base + node id` (an EDS's `$NODEID+base`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DefaultValue {
    /// A number.
    Num(u32),
    /// `$NODEID + base`.
    NodeId(u32),
    /// A string.
    Text(&'static str),
}

/// One entry (index, sub-index) of the dictionary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ObjectInfo {
    /// Index.
    pub index: u16,
    /// Sub-index (0 for a plain variable).
    pub sub: u8,
    /// Parameter name (as in the EDS).
    pub name: &'static str,
    /// Type.
    pub dtype: DataType,
    /// Access.
    pub access: Access,
    /// PDO mapping.
    pub mapping: Mapping,
    /// Default value.
    pub default: DefaultValue,
}

const fn o(
    index: u16,
    sub: u8,
    name: &'static str,
    dtype: DataType,
    access: Access,
    mapping: Mapping,
    default: DefaultValue,
) -> ObjectInfo {
    ObjectInfo { index, sub, name, dtype, access, mapping, default }
}

use Access::{Const, Ro, Rw};
use DataType::{Str, I32, I8, U16, U32, U8};
use DefaultValue::{NodeId, Num, Text};
use Mapping::{No, Rpdo, Tpdo};

/// Device type 0x1000: CiA 402 (profile 0x0192 = 402), servo drive (additional information 0x0002).
pub const DEVICE_TYPE: u32 = 0x0002_0192;
/// Vendor-ID 0x1018:01 of the simulated drive (not a CiA-assigned number: a simulation's own).
pub const VENDOR_ID: u32 = 0x0053_4E47;
/// Product code 0x1018:02.
pub const PRODUCT_CODE: u32 = 0x0000_0402;
/// Revision 0x1018:03.
pub const REVISION: u32 = 0x0001_0000;
/// Bit 31 of a PDO COB-ID: the PDO is invalid (disabled).
pub const COB_INVALID: u32 = 1 << 31;
/// Bit 29 of a PDO COB-ID: 29-bit identifier.
pub const COB_EXTENDED: u32 = 1 << 29;
/// Modes of operation 0x6060: profile velocity mode.
pub const MODE_PROFILE_VELOCITY: i8 = 3;
/// PDOs of each direction the drive has.
pub const PDOS: usize = 2;
/// Mapping entries per PDO.
pub const MAP_ENTRIES: usize = 8;

macro_rules! pdo_objects {
    ($comm:expr, $map:expr, $cob1:expr, $cob2:expr, $map1:expr, $map2:expr, $count1:expr, $count2:expr, $name:literal) => {
        [
            o($comm, 0, "Highest sub-index supported", U8, Const, No, Num(2)),
            o($comm, 1, concat!("COB-ID used by ", $name, "1"), U32, Rw, No, $cob1),
            o($comm, 2, "Transmission type", U8, Rw, No, Num(0xFF)),
            o($comm + 1, 0, "Highest sub-index supported", U8, Const, No, Num(2)),
            o($comm + 1, 1, concat!("COB-ID used by ", $name, "2"), U32, Rw, No, $cob2),
            o($comm + 1, 2, "Transmission type", U8, Rw, No, Num(0xFF)),
            o($map, 0, "Number of mapped objects", U8, Rw, No, Num($count1)),
            o($map, 1, "Mapped object 1", U32, Rw, No, Num($map1)),
            o($map, 2, "Mapped object 2", U32, Rw, No, Num(0)),
            o($map, 3, "Mapped object 3", U32, Rw, No, Num(0)),
            o($map, 4, "Mapped object 4", U32, Rw, No, Num(0)),
            o($map, 5, "Mapped object 5", U32, Rw, No, Num(0)),
            o($map, 6, "Mapped object 6", U32, Rw, No, Num(0)),
            o($map, 7, "Mapped object 7", U32, Rw, No, Num(0)),
            o($map, 8, "Mapped object 8", U32, Rw, No, Num(0)),
            o($map + 1, 0, "Number of mapped objects", U8, Rw, No, Num($count2)),
            o($map + 1, 1, "Mapped object 1", U32, Rw, No, Num($map2)),
            o($map + 1, 2, "Mapped object 2", U32, Rw, No, Num(0)),
            o($map + 1, 3, "Mapped object 3", U32, Rw, No, Num(0)),
            o($map + 1, 4, "Mapped object 4", U32, Rw, No, Num(0)),
            o($map + 1, 5, "Mapped object 5", U32, Rw, No, Num(0)),
            o($map + 1, 6, "Mapped object 6", U32, Rw, No, Num(0)),
            o($map + 1, 7, "Mapped object 7", U32, Rw, No, Num(0)),
            o($map + 1, 8, "Mapped object 8", U32, Rw, No, Num(0)),
        ]
    };
}

const RPDO_OBJECTS: [ObjectInfo; 24] =
    pdo_objects!(0x1400, 0x1600, NodeId(0x200), NodeId(COB_INVALID | 0x300), 0x6040_0010, 0, 1, 0, "RPDO");
const TPDO_OBJECTS: [ObjectInfo; 24] =
    pdo_objects!(0x1800, 0x1A00, NodeId(0x180), NodeId(COB_INVALID | 0x280), 0x6041_0010, 0, 1, 0, "TPDO");

const COMM_OBJECTS: [ObjectInfo; 10] = [
    o(0x1000, 0, "Device type", U32, Ro, No, Num(DEVICE_TYPE)),
    o(0x1001, 0, "Error register", U8, Ro, Tpdo, Num(0)),
    o(0x1008, 0, "Manufacturer device name", Str, Const, No, Text("sang simulated drive")),
    o(0x100A, 0, "Manufacturer software version", Str, Const, No, Text("0.1.0")),
    o(0x1017, 0, "Producer heartbeat time", U16, Rw, No, Num(0)),
    o(0x1018, 0, "Highest sub-index supported", U8, Const, No, Num(4)),
    o(0x1018, 1, "Vendor-ID", U32, Ro, No, Num(VENDOR_ID)),
    o(0x1018, 2, "Product code", U32, Ro, No, Num(PRODUCT_CODE)),
    o(0x1018, 3, "Revision number", U32, Ro, No, Num(REVISION)),
    o(0x1018, 4, "Serial number", U32, Ro, No, NodeId(0)),
];

const PROFILE_OBJECTS: [ObjectInfo; 8] = [
    o(0x6040, 0, "Controlword", U16, Rw, Rpdo, Num(0)),
    o(0x6041, 0, "Statusword", U16, Ro, Tpdo, Num(0)),
    o(0x6060, 0, "Modes of operation", I8, Rw, No, Num(0)),
    o(0x6061, 0, "Modes of operation display", I8, Ro, Tpdo, Num(0)),
    o(0x6064, 0, "Position actual value", I32, Ro, Tpdo, Num(0)),
    o(0x606C, 0, "Velocity actual value", I32, Ro, Tpdo, Num(0)),
    o(0x60FF, 0, "Target velocity", I32, Rw, Rpdo, Num(0)),
    o(0x6502, 0, "Supported drive modes", U32, Ro, No, Num(1 << 2)),
];

const fn build() -> [ObjectInfo; N_OBJECTS] {
    let mut out = [COMM_OBJECTS[0]; N_OBJECTS];
    let mut n = append(&mut out, 0, &COMM_OBJECTS);
    n = append(&mut out, n, &RPDO_OBJECTS);
    n = append(&mut out, n, &TPDO_OBJECTS);
    append(&mut out, n, &PROFILE_OBJECTS);
    out
}

/// Copies `from` into `out` at `n` (a const fn cannot use `copy_from_slice`); returns the end.
const fn append(out: &mut [ObjectInfo; N_OBJECTS], mut n: usize, from: &[ObjectInfo]) -> usize {
    let mut i = 0;
    while i < from.len() {
        out[n] = from[i];
        n += 1;
        i += 1;
    }
    n
}

/// Entries in the dictionary.
pub const N_OBJECTS: usize = 10 + 24 + 24 + 8;

/// The simulated drive's dictionary, in index order within each block (communication, RPDO,
/// TPDO, profile).
pub const OBJECTS: [ObjectInfo; N_OBJECTS] = build();

/// Where an object is in [`OBJECTS`].
pub fn find(index: u16, sub: u8) -> Result<usize, AbortCode> {
    let mut index_seen = false;
    for (i, e) in OBJECTS.iter().enumerate() {
        if e.index == index {
            index_seen = true;
            if e.sub == sub {
                return Ok(i);
            }
        }
    }
    Err(if index_seen { AbortCode::NO_SUB_INDEX } else { AbortCode::NO_OBJECT })
}

fn slot(index: u16, sub: u8) -> usize {
    // Only called with entries of the table; index 0 (device type) otherwise.
    find(index, sub).unwrap_or(0)
}

/// A PDO as its communication and mapping parameters configure it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PdoConfig {
    /// The PDO is valid (bit 31 clear).
    pub valid: bool,
    /// The 11-bit COB-ID.
    pub cob_id: u16,
    /// Transmission type.
    pub transmission: u8,
    /// Mapped entries (`index << 16 | sub << 8 | bits`), `count` of them.
    pub map: [u32; MAP_ENTRIES],
    /// Number of mapped entries.
    pub count: u8,
}

/// The values of the dictionary; the drive's process data lives here.
#[derive(Debug, Clone)]
pub struct SimDictionary {
    node: u8,
    values: [u32; N_OBJECTS],
    /// Bumped on every accepted write to a PDO communication or mapping parameter.
    pub pdo_generation: u32,
}

impl SimDictionary {
    /// The dictionary of node `node` with every default.
    pub fn new(node: u8) -> Self {
        let mut values = [0u32; N_OBJECTS];
        for (v, e) in values.iter_mut().zip(OBJECTS.iter()) {
            *v = match e.default {
                Num(x) => x,
                NodeId(b) => b.wrapping_add(u32::from(node)),
                Text(_) => 0,
            };
        }
        Self { node, values, pdo_generation: 0 }
    }

    /// Back to the defaults (NMT reset communication / reset node).
    pub fn reset(&mut self) {
        let g = self.pdo_generation.wrapping_add(1);
        *self = Self::new(self.node);
        self.pdo_generation = g;
    }

    /// The value of an entry as raw bits (sign-extended types as their two's complement).
    pub fn get(&self, index: u16, sub: u8) -> u32 {
        self.values[slot(index, sub)]
    }

    /// Sets an entry without the SDO rules (the drive's own process data: statusword, actual values).
    pub fn set(&mut self, index: u16, sub: u8, v: u32) {
        self.values[slot(index, sub)] = v;
    }

    /// RPDO `n` (0-based) or TPDO `n` as configured.
    pub fn pdo(&self, tpdo: bool, n: usize) -> PdoConfig {
        let (comm, map) = if tpdo { (0x1800, 0x1A00) } else { (0x1400, 0x1600) };
        let n = n.min(PDOS - 1) as u16;
        let cob = self.get(comm + n, 1);
        let mut m = [0u32; MAP_ENTRIES];
        for (i, x) in m.iter_mut().enumerate() {
            *x = self.get(map + n, i as u8 + 1);
        }
        PdoConfig {
            valid: cob & COB_INVALID == 0,
            cob_id: (cob & 0x7FF) as u16,
            transmission: self.get(comm + n, 2) as u8,
            map: m,
            count: (self.get(map + n, 0) as u8).min(MAP_ENTRIES as u8),
        }
    }

    /// Is `index` a PDO parameter object; which direction, which PDO, comm or mapping?
    fn pdo_object(index: u16) -> Option<(bool, u16, bool)> {
        match index {
            0x1400..=0x1401 => Some((false, index - 0x1400, false)),
            0x1600..=0x1601 => Some((false, index - 0x1600, true)),
            0x1800..=0x1801 => Some((true, index - 0x1800, false)),
            0x1A00..=0x1A01 => Some((true, index - 0x1A00, true)),
            _ => None,
        }
    }

    fn check_mapping_entry(tpdo: bool, entry: u32) -> Result<(), AbortCode> {
        if entry == 0 {
            return Ok(());
        }
        let (index, sub, bits) = ((entry >> 16) as u16, (entry >> 8) as u8, entry as u8);
        let e = find(index, sub).map_err(|_| AbortCode::NOT_MAPPABLE)?;
        let e = OBJECTS[e];
        let want = if tpdo { Mapping::Tpdo } else { Mapping::Rpdo };
        if e.mapping != want || usize::from(bits) != 8 * e.dtype.size() {
            return Err(AbortCode::NOT_MAPPABLE);
        }
        Ok(())
    }

    fn write_checked(&mut self, index: u16, sub: u8, v: u32) -> Result<(), AbortCode> {
        if let Some((tpdo, n, is_map)) = Self::pdo_object(index) {
            let comm = if tpdo { 0x1800 } else { 0x1400 } + n;
            let map = if tpdo { 0x1A00 } else { 0x1600 } + n;
            let valid = self.get(comm, 1) & COB_INVALID == 0;
            if is_map {
                if valid {
                    return Err(AbortCode::DEVICE_STATE);
                }
                if sub == 0 {
                    if usize::try_from(v).map_or(true, |c| c > MAP_ENTRIES) {
                        return Err(AbortCode::INVALID_VALUE);
                    }
                    let bits: u32 = (1..=v).map(|i| self.get(map, i as u8) & 0xFF).sum();
                    if bits > 64 {
                        return Err(AbortCode::PDO_TOO_LONG);
                    }
                } else {
                    if self.get(map, 0) != 0 {
                        return Err(AbortCode::DEVICE_STATE);
                    }
                    Self::check_mapping_entry(tpdo, v)?;
                }
            } else if sub == 1 {
                let old = self.get(comm, 1);
                if v & COB_EXTENDED != 0 || (valid && v & COB_INVALID == 0 && (v & 0x7FF) != (old & 0x7FF)) {
                    return Err(AbortCode::INVALID_VALUE);
                }
            }
            self.pdo_generation = self.pdo_generation.wrapping_add(1);
        }
        if index == 0x6060 {
            let mode = v as u8 as i8;
            if mode != 0 && mode != MODE_PROFILE_VELOCITY {
                return Err(AbortCode::INVALID_VALUE);
            }
        }
        self.set(index, sub, v);
        Ok(())
    }
}

impl ObjectDictionary for SimDictionary {
    fn read(&self, index: u16, sub: u8, out: &mut [u8; SDO_MAX_LEN]) -> Result<usize, AbortCode> {
        let i = find(index, sub)?;
        let e = OBJECTS[i];
        if let Text(s) = e.default {
            let n = s.len().min(SDO_MAX_LEN);
            out[..n].copy_from_slice(&s.as_bytes()[..n]);
            return Ok(n);
        }
        let n = e.dtype.size();
        out[..n].copy_from_slice(&self.values[i].to_le_bytes()[..n]);
        Ok(n)
    }

    fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), AbortCode> {
        let i = find(index, sub)?;
        let e = OBJECTS[i];
        if e.access != Access::Rw {
            return Err(AbortCode::READ_ONLY);
        }
        let n = e.dtype.size();
        if n == 0 || data.len() != n {
            return Err(if data.len() > n { AbortCode::LENGTH_TOO_HIGH } else { AbortCode::LENGTH_TOO_LOW });
        }
        let mut b = [0u8; 4];
        b[..n].copy_from_slice(data);
        self.write_checked(index, sub, u32::from_le_bytes(b))
    }
}
