//! SDO and boot-up: the SDO client against the simulated drive's server (expedited, segmented,
//! aborts, timeouts, protocol errors), the drive's dictionary rules, the EDS of the simulated drive
//! against the dictionary it serves, the DCF's boot configuration, the master's boot from power-on
//! (and its failures, each with the wheels never commanded), a drive rebooting while started, and
//! the TPDO freshness stop.

use std::time::Duration;

mod common;
use common::{Rig, TICK};

use sang_drivers::can::boot::{BootError, BootPhase};
use sang_drivers::can::canopen::{self, NmtState, Service};
use sang_drivers::can::cia402::State;
use sang_drivers::can::drive_od::{self, Access, DefaultValue, Mapping};
use sang_drivers::can::eds::{self, DeviceConfig, Eds, SdoWrite};
use sang_drivers::can::master::{
    ConfigError, LEFT, RIGHT, STOP_BOOT, STOP_BOOTING, STOP_HEARTBEAT_LOST, STOP_PDO_STALE,
};
use sang_drivers::can::sdo::{
    self, AbortCode, Direction, ObjectDictionary, SdoClient, SdoError, SdoServer, SdoStep,
};
use sang_drivers::can::{
    BaseCommand, BaseConfig, BaseDriver, CanBus, CanFrame, MemBus, SimDrive, SimDriveConfig, StopCause,
};

// ---------------------------------------------------------------------------------------------
// SDO client against the simulated drive's server.

/// A drive booted (pre-operational) on port 1 of a bus, the client on port 0.
struct Pair {
    bus: MemBus,
    drive: SimDrive,
    t: Duration,
}

impl Pair {
    fn new() -> Self {
        let mut p =
            Self { bus: MemBus::new(2, 64), drive: SimDrive::new(SimDriveConfig::new(1)), t: Duration::ZERO };
        p.run_drive(3);
        while p.bus.port(0).try_recv().unwrap().is_some() {}
        assert_eq!(p.drive.nmt_state(), NmtState::PreOperational);
        p
    }
    fn run_drive(&mut self, ticks: u32) {
        for _ in 0..ticks {
            self.drive.process(self.t, &mut self.bus.port(1));
            self.t += TICK;
        }
    }
    /// Runs one transfer to its end: each "tick" the drive runs and the client reads its answers.
    fn transfer(&mut self, c: &mut SdoClient, first: CanFrame) -> (Result<(), SdoError>, Vec<CanFrame>) {
        let mut sent = vec![first];
        self.bus.port(0).send(&first).unwrap();
        for _ in 0..20 {
            self.run_drive(1);
            while let Some(f) = self.bus.port(0).try_recv().unwrap() {
                let SdoStep { send, done } = c.on_frame(&f);
                if let Some(s) = send {
                    sent.push(s);
                    self.bus.port(0).send(&s).unwrap();
                }
                if let Some(d) = done {
                    return (d, sent);
                }
            }
            let SdoStep { send, done } = c.tick();
            if let Some(s) = send {
                sent.push(s);
                self.bus.port(0).send(&s).unwrap();
            }
            if let Some(d) = done {
                return (d, sent);
            }
        }
        panic!("transfer never ended");
    }
}

#[test]
fn sdo_expedited_and_segmented_uploads_and_an_expedited_download() {
    let mut p = Pair::new();
    let mut c = SdoClient::new(1, 3);
    let f = c.upload(0x1000, 0).unwrap();
    assert_eq!((f.id(), f.data()), (0x601, &[0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0][..]));
    let (r, sent) = p.transfer(&mut c, f);
    assert_eq!(r, Ok(()));
    assert_eq!(sent.len(), 1, "expedited: one request");
    assert_eq!(c.data_u32(), drive_od::DEVICE_TYPE);

    // 0x1008 is 20 bytes: initiate + three segments.
    let f = c.upload(0x1008, 0).unwrap();
    let (r, sent) = p.transfer(&mut c, f);
    assert_eq!(r, Ok(()));
    assert_eq!(c.data(), b"sang simulated drive");
    assert_eq!(sent.len(), 4, "{sent:x?}");
    assert_eq!(sent[1].data()[0], 0x60, "first segment request, toggle 0");
    assert_eq!(sent[2].data()[0], 0x70, "second, toggle 1");

    let f = c.download(0x1017, 0, &20u16.to_le_bytes()).unwrap();
    assert_eq!(f.data(), &[0x2B, 0x17, 0x10, 0x00, 20, 0, 0, 0]);
    assert_eq!(p.transfer(&mut c, f).0, Ok(()));
    assert_eq!(p.drive.dictionary().get(0x1017, 0), 20);
}

#[test]
fn sdo_aborts_are_typed_and_name_node_object_code_and_meaning() {
    let mut p = Pair::new();
    let mut c = SdoClient::new(1, 3);
    let f = c.download(0x1000, 0, &[1, 2, 3, 4]).unwrap();
    let (r, _) = p.transfer(&mut c, f);
    let e = r.unwrap_err();
    assert_eq!(
        e,
        SdoError::Abort {
            node: 1,
            dir: Direction::Download,
            index: 0x1000,
            sub: 0,
            code: AbortCode::READ_ONLY
        }
    );
    assert_eq!(
        e.to_string(),
        "node 1: SDO write of 0x1000:00 aborted by the drive: 0x06010002 (attempt to write a read only object)"
    );
    let f = c.upload(0x2345, 0).unwrap();
    assert_eq!(p.transfer(&mut c, f).0.unwrap_err().to_string(),
        "node 1: SDO read of 0x2345:00 aborted by the drive: 0x06020000 (object does not exist in the object dictionary)");
    let f = c.upload(0x1018, 9).unwrap();
    assert!(matches!(p.transfer(&mut c, f).0, Err(SdoError::Abort { code: AbortCode::NO_SUB_INDEX, .. })));
    let f = c.download(0x1017, 0, &[1]).unwrap();
    assert!(matches!(p.transfer(&mut c, f).0, Err(SdoError::Abort { code: AbortCode::LENGTH_TOO_LOW, .. })));
    assert_eq!(AbortCode(0x1234_5678).meaning(), "unknown abort code");
}

#[test]
fn sdo_timeout_is_counted_in_ticks_and_the_client_aborts() {
    let mut p = Pair::new();
    p.drive.set_sdo_silent(true);
    let mut c = SdoClient::new(1, 4);
    let f = c.upload(0x1018, 1).unwrap();
    let (r, sent) = p.transfer(&mut c, f);
    assert_eq!(
        r,
        Err(SdoError::Timeout { node: 1, dir: Direction::Upload, index: 0x1018, sub: 1, ticks: 4 })
    );
    assert_eq!(sent.len(), 2);
    assert_eq!(sent[1].data(), &[0x80, 0x18, 0x10, 0x01, 0x00, 0x00, 0x04, 0x05], "abort 0x05040000");
    assert!(!c.busy());
    assert!(r.unwrap_err().to_string().contains("timed out after 4 cycles"));
    // Ticks, not time: an idle client never times out, a busy one after exactly 4 ticks.
    let mut c = SdoClient::new(1, 4);
    assert_eq!(c.tick(), SdoStep::default());
    c.upload(0x1000, 0).unwrap();
    for _ in 0..3 {
        assert_eq!(c.tick().done, None);
    }
    assert!(matches!(c.tick().done, Some(Err(SdoError::Timeout { .. }))));
}

#[test]
fn sdo_protocol_errors_end_the_transfer_with_an_abort_to_the_server() {
    let mut c = SdoClient::new(5, 3);
    c.upload(0x1000, 0).unwrap();
    // An answer about another object.
    let other = CanFrame::new(0x585, &[0x43, 0x01, 0x10, 0x00, 1, 0, 0, 0]).unwrap();
    let s = c.on_frame(&other);
    assert!(matches!(s.done, Some(Err(SdoError::Protocol { node: 5, index: 0x1000, .. }))), "{s:?}");
    assert_eq!(s.send.unwrap().data()[0], 0x80);
    // A segmented upload whose second segment repeats the toggle bit.
    c.upload(0x1008, 0).unwrap();
    let init = CanFrame::new(0x585, &[0x41, 0x08, 0x10, 0x00, 14, 0, 0, 0]).unwrap();
    assert_eq!(c.on_frame(&init).send.unwrap().data()[0], 0x60);
    let seg0 = CanFrame::new(0x585, &[0x00, b'a', b'b', b'c', b'd', b'e', b'f', b'g']).unwrap();
    assert_eq!(c.on_frame(&seg0).send.unwrap().data()[0], 0x70);
    let s = c.on_frame(&seg0);
    assert!(matches!(s.done, Some(Err(SdoError::Protocol { code: AbortCode::TOGGLE_BIT, .. }))), "{s:?}");
    // Short frames, other COB-IDs and frames while idle are not ours or are rejected.
    assert_eq!(c.on_frame(&CanFrame::new(0x586, &[0x60, 0, 0, 0, 0, 0, 0, 0]).unwrap()), SdoStep::default());
    assert!(c.upload(0x1000, 0).is_ok());
    assert!(matches!(c.upload(0x1000, 0), Err(SdoError::Busy { node: 5 })));
    let s = c.on_frame(&CanFrame::new(0x585, &[0x43]).unwrap());
    assert!(matches!(s.done, Some(Err(SdoError::Protocol { .. }))));
    assert!(matches!(
        c.download(0x2000, 0, &[0; 40]),
        Err(SdoError::TooLong { len: 40, dir: Direction::Download, .. })
    ));
}

/// A dictionary of one writable 32-byte string, for segmented downloads.
#[derive(Default)]
struct Scratch(Vec<u8>);
impl ObjectDictionary for Scratch {
    fn read(&self, index: u16, _: u8, out: &mut [u8; sdo::SDO_MAX_LEN]) -> Result<usize, AbortCode> {
        if index != 0x2000 {
            return Err(AbortCode::NO_OBJECT);
        }
        out[..self.0.len()].copy_from_slice(&self.0);
        Ok(self.0.len())
    }
    fn write(&mut self, index: u16, _: u8, data: &[u8]) -> Result<(), AbortCode> {
        if index != 0x2000 {
            return Err(AbortCode::NO_OBJECT);
        }
        self.0 = data.to_vec();
        Ok(())
    }
}

/// Runs a transfer from its first request `f` to its end, the server answering every frame;
/// returns how it ended and how many requests the client sent.
fn exchange(
    c: &mut SdoClient,
    server: &mut SdoServer,
    od: &mut Scratch,
    mut f: CanFrame,
) -> (Result<(), SdoError>, usize) {
    let mut frames = 0;
    loop {
        frames += 1;
        let resp = server.handle(od, &f).expect("a response");
        let s = c.on_frame(&resp);
        if let Some(d) = s.done {
            return (d, frames);
        }
        f = s.send.unwrap();
    }
}

#[test]
fn sdo_segmented_download_and_upload_round_trip_through_a_server() {
    for len in [5usize, 7, 8, 14, 15, 32] {
        let data: Vec<u8> = (0..len as u8).map(|b| b.wrapping_mul(37)).collect();
        let mut od = Scratch::default();
        let mut server = SdoServer::new(9);
        let mut c = SdoClient::new(9, 2);
        let f = c.download(0x2000, 0, &data).unwrap();
        assert_eq!(f.data()[0], 0x21, "segmented, size indicated");
        let (done, frames) = exchange(&mut c, &mut server, &mut od, f);
        assert_eq!(done, Ok(()));
        assert_eq!(frames, 1 + len.div_ceil(7), "len {len}");
        assert_eq!(od.0, data);
        let f = c.upload(0x2000, 0).unwrap();
        let (done, _) = exchange(&mut c, &mut server, &mut od, f);
        assert_eq!(done, Ok(()));
        assert_eq!(c.data(), &data[..]);
    }
}

#[test]
fn the_drive_dictionary_enforces_the_pdo_rules_of_cia_301() {
    let mut od = drive_od::SimDictionary::new(3);
    // RPDO1 is valid out of the box: its mapping cannot change.
    assert_eq!(od.write(0x1600, 0, &[0]), Err(AbortCode::DEVICE_STATE));
    assert_eq!(od.write(0x1400, 1, &0x203u32.to_le_bytes()), Ok(()), "same COB-ID while valid is fine");
    assert_eq!(od.write(0x1400, 1, &0x204u32.to_le_bytes()), Err(AbortCode::INVALID_VALUE));
    assert_eq!(od.write(0x1400, 1, &(0x8000_0203u32).to_le_bytes()), Ok(()));
    // Entries only while sub 0 is 0.
    assert_eq!(od.write(0x1600, 1, &0x6040_0010u32.to_le_bytes()), Err(AbortCode::DEVICE_STATE));
    assert_eq!(od.write(0x1600, 0, &[0]), Ok(()));
    assert_eq!(
        od.write(0x1600, 2, &0x6041_0010u32.to_le_bytes()),
        Err(AbortCode::NOT_MAPPABLE),
        "statusword into an RPDO"
    );
    assert_eq!(
        od.write(0x1600, 2, &0x60FF_0010u32.to_le_bytes()),
        Err(AbortCode::NOT_MAPPABLE),
        "wrong length"
    );
    assert_eq!(od.write(0x1600, 2, &0x60FF_0020u32.to_le_bytes()), Ok(()));
    for s in 3..=8 {
        assert_eq!(od.write(0x1600, s, &0x60FF_0020u32.to_le_bytes()), Ok(()));
    }
    assert_eq!(od.write(0x1600, 8, &[0; 4]), Ok(()));
    assert_eq!(od.write(0x1600, 0, &[8]), Err(AbortCode::PDO_TOO_LONG), "more than 64 bits");
    assert_eq!(od.write(0x1600, 0, &[9]), Err(AbortCode::INVALID_VALUE));
    assert_eq!(od.write(0x1600, 0, &[2]), Ok(()));
    assert_eq!(od.write(0x1400, 1, &(0x2000_0203u32).to_le_bytes()), Err(AbortCode::INVALID_VALUE), "29-bit");
    assert_eq!(od.write(0x6060, 0, &[1]), Err(AbortCode::INVALID_VALUE), "profile position not supported");
    assert_eq!(od.write(0x6060, 0, &[3]), Ok(()));
    assert_eq!(od.write(0x6041, 0, &[0, 0]), Err(AbortCode::READ_ONLY));
    assert_eq!(od.write(0x1018, 0, &[4]), Err(AbortCode::READ_ONLY));
    let pdo = od.pdo(false, 0);
    assert!(!pdo.valid);
    assert_eq!((pdo.cob_id, pdo.count, pdo.map[0], pdo.map[1]), (0x203, 2, 0x6040_0010, 0x60FF_0020));
}

// ---------------------------------------------------------------------------------------------
// Device descriptions.

fn eds_path(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("eds").join(name)
}

#[test]
fn the_simulated_drives_eds_describes_exactly_the_dictionary_it_serves() {
    let eds = Eds::load(&eds_path("sang_sim_drive.eds")).unwrap();
    assert_eq!(eds.product_name, "sang simulated drive");
    let node = 7;
    let objects = sang_drivers::can::drive_sim::dictionary_objects();
    assert_eq!(eds.objects.len(), objects.len(), "same number of entries");
    let od = drive_od::SimDictionary::new(node);
    for o in objects {
        let e = eds
            .object(o.index, o.sub)
            .unwrap_or_else(|| panic!("{:04X}sub{} not in the EDS", o.index, o.sub));
        assert_eq!(e.data_type, o.dtype.code(), "{:04X}sub{} data type", o.index, o.sub);
        assert_eq!(e.access, o.access.eds(), "{:04X}sub{} access", o.index, o.sub);
        assert_eq!(e.pdo_mapping, o.mapping != Mapping::No, "{:04X}sub{} PDOMapping", o.index, o.sub);
        assert_eq!(e.name, o.name, "{:04X}sub{} name", o.index, o.sub);
        let d = e.default.as_deref().unwrap();
        match o.default {
            DefaultValue::Text(t) => assert_eq!(d, t),
            _ => {
                let v = eds::parse_value(d, node).unwrap();
                let size = o.dtype.size() * 8;
                let mask = if size == 32 { u64::from(u32::MAX) } else { (1u64 << size) - 1 };
                assert_eq!(
                    v & mask,
                    u64::from(od.get(o.index, o.sub)),
                    "{:04X}sub{} default",
                    o.index,
                    o.sub
                );
            }
        }
        assert!(o.access != Access::Rw || e.writable());
    }
}

#[test]
fn the_dcf_gives_the_boot_its_writes_in_cia_301_order() {
    let dc = DeviceConfig::parse(eds::BASE_DRIVE_DCF, 2).unwrap();
    assert_eq!(dc.device_type, 0x0002_0192);
    assert_eq!((dc.vendor_id, dc.product_code), (Some(drive_od::VENDOR_ID), Some(drive_od::PRODUCT_CODE)));
    let w = |index, sub, len, value| SdoWrite { index, sub, len, value };
    let expected = [
        w(0x1017, 0, 2, 20),
        w(0x1400, 1, 4, 0x8000_0202),
        w(0x1400, 2, 1, 1),
        w(0x1600, 0, 1, 0),
        w(0x1600, 1, 4, 0x6040_0010),
        w(0x1600, 2, 4, 0x60FF_0020),
        w(0x1600, 0, 1, 2),
        w(0x1400, 1, 4, 0x202),
        w(0x1800, 1, 4, 0x8000_0182),
        w(0x1800, 2, 1, 1),
        w(0x1A00, 0, 1, 0),
        w(0x1A00, 1, 4, 0x6041_0010),
        w(0x1A00, 2, 4, 0x606C_0020),
        w(0x1A00, 0, 1, 2),
        w(0x1800, 1, 4, 0x182),
        w(0x1801, 1, 4, 0x8000_0282),
        w(0x1801, 2, 1, 1),
        w(0x1A01, 0, 1, 0),
        w(0x1A01, 1, 4, 0x6064_0020),
        w(0x1A01, 0, 1, 1),
        w(0x1801, 1, 4, 0x282),
        w(0x6060, 0, 1, 3),
    ];
    assert_eq!(&dc.writes[..], &expected[..]);
    assert_eq!(eds::parse_value("$NODEID+0x180", 3), Some(0x183));
    assert_eq!(eds::parse_value("0x180 + $nodeid", 3), Some(0x183));
    assert_eq!(eds::parse_value("017", 0), Some(15), "CiA 306: a leading 0 is octal");
    assert_eq!(eds::parse_value("0x", 0), None);
}

#[test]
fn a_description_the_master_cannot_drive_is_refused_at_start_up() {
    let cfg = BaseConfig::default();
    let edit = |from: &str, to: &str| {
        let text = eds::BASE_DRIVE_DCF.replace(from, to);
        assert_ne!(text, eds::BASE_DRIVE_DCF, "{from} is in the DCF");
        DeviceConfig::parse(&text, 1).unwrap()
    };
    let good = DeviceConfig::sim_drive(2).unwrap();
    let try_left = |dc: DeviceConfig| BaseDriver::with_devices(cfg, [dc, good.clone()]).map(|_| ());
    assert_eq!(try_left(DeviceConfig::sim_drive(1).unwrap()), Ok(()));
    let e = try_left(edit("ParameterValue=0x606C0020", "ParameterValue=0x60640020")).unwrap_err();
    assert!(matches!(e, ConfigError::Layout { node: 1, .. }), "{e}");
    assert!(e.to_string().contains("0x180+id"), "{e}");
    let e = try_left(edit("ParameterValue=3", "ParameterValue=0")).unwrap_err();
    assert!(e.to_string().contains("0x6060"), "{e}");
    let e = try_left(edit("ParameterValue=20", "ParameterValue=80")).unwrap_err();
    assert!(e.to_string().contains("0x1017"), "{e}");
    // Garbage in the file is a typed error naming the section.
    let e = DeviceConfig::parse(
        &eds::BASE_DRIVE_DCF.replace("ParameterValue=0x60FF0020", "ParameterValue=0x60FG0020"),
        1,
    )
    .unwrap_err();
    assert!(e.to_string().contains("1600sub2"), "{e}");
    assert!(matches!(DeviceConfig::parse("[1000]\nDataType=0x0007\n", 1), Err(eds::EdsError::Missing(_))));
}

// ---------------------------------------------------------------------------------------------
// The master's boot.

impl Rig {
    /// PDOs the master sent (RPDO1 of either drive), and RPDOs the drives took over.
    fn pdos_sent(&self) -> usize {
        self.frames()
            .iter()
            .filter(|(_, f)| matches!(canopen::classify(f.id()), Service::Rpdo1(_)) || f.id() == 0x080)
            .count()
            + self.drives.iter().map(|d| d.stats().rpdos as usize).sum::<usize>()
    }
}

fn go() -> Option<BaseCommand> {
    Some(BaseCommand { v: 0.4, w: 0.1 })
}

#[test]
fn the_master_boots_both_drives_over_sdo_then_drives_them() {
    let mut rig = Rig::new(BaseConfig::default());
    let mut booted_at = None;
    for k in 0..60 {
        let s = rig.cycle(go());
        if booted_at.is_none() && s.stop_flags & STOP_BOOTING == 0 {
            booted_at = Some(k);
        }
        if booted_at.is_none() {
            assert!(s.drives.iter().all(|d| d.target_velocity == 0));
        }
    }
    let booted_at = booted_at.expect("booted");
    assert!(rig.master.started());
    let s = rig.last;
    assert_eq!(s.stop_flags, 0, "{s:?}");
    assert!(rig.drives.iter().all(|d| d.state() == State::OperationEnabled && d.velocity() != 0.0));
    for side in [LEFT, RIGHT] {
        let b = rig.master.boot(side);
        assert_eq!(b.phase(), BootPhase::Ready);
        assert_eq!(b.identity(), (drive_od::DEVICE_TYPE, drive_od::VENDOR_ID, drive_od::PRODUCT_CODE));
        assert_eq!(b.transfers(), 3 + 22);
        // The drive holds what the DCF says.
        let od = rig.drives[side].dictionary();
        let node = u16::from(side as u8 + 1);
        let r = od.pdo(false, 0);
        assert!(r.valid && r.cob_id == 0x200 + node && r.transmission == 1);
        assert_eq!(&r.map[..2], &[0x6040_0010, 0x60FF_0020]);
        let t2 = od.pdo(true, 1);
        assert!(t2.valid && t2.cob_id == 0x280 + node && t2.map[0] == 0x6064_0020);
        assert_eq!(od.get(0x6060, 0), 3);
        assert_eq!(od.get(0x1017, 0), 20);
    }
    // Booting takes one SDO exchange per cycle per drive (both in parallel): 25 transfers plus the
    // reset and the boot-up message.
    assert!(booted_at <= 30, "booted at cycle {booted_at}");

    // On the wire: reset, boot-up, SDO, and only then NMT start, and only then PDOs; per drive
    // the PDO is disabled before its mapping is written and enabled after.
    let frames = rig.frames();
    for node in [1u8, 2] {
        let pos = |pred: &dyn Fn(&CanFrame) -> bool| frames.iter().position(|(_, f)| pred(f)).unwrap();
        let reset = pos(&|f| f.id() == 0 && f.data() == [0x82, node]);
        let boot = pos(&|f| f.id() == 0x700 + u32::from(node) && f.data() == [0]);
        let first_sdo = pos(&|f| f.id() == 0x600 + u32::from(node));
        let start = pos(&|f| f.id() == 0 && f.data() == [0x01, node]);
        let first_pdo = pos(&|f| f.id() == 0x200 + u32::from(node));
        let last_sdo = frames.iter().rposition(|(_, f)| f.id() == 0x600 + u32::from(node)).unwrap();
        assert!(
            reset < boot && boot < first_sdo && last_sdo < start && start < first_pdo,
            "{node}: {reset} {boot} {first_sdo} {last_sdo} {start} {first_pdo}"
        );
        let writes: Vec<(u16, u8, u32)> = frames
            .iter()
            .filter(|(_, f)| f.id() == 0x600 + u32::from(node) && f.data()[0] >> 5 == 1)
            .map(|(_, f)| {
                let d = f.data();
                (u16::from_le_bytes([d[1], d[2]]), d[3], u32::from_le_bytes([d[4], d[5], d[6], d[7]]))
            })
            .collect();
        let at = |w: (u16, u8, u32)| writes.iter().position(|&x| x == w).unwrap();
        let n = u32::from(node);
        assert!(at((0x1400, 1, 0x8000_0200 + n)) < at((0x1600, 0, 0)));
        assert!(at((0x1600, 0, 0)) < at((0x1600, 2, 0x60FF_0020)));
        assert!(at((0x1600, 2, 0x60FF_0020)) < at((0x1600, 0, 2)));
        assert!(at((0x1600, 0, 2)) < at((0x1400, 1, 0x200 + n)));
    }
    assert_eq!(rig.drives.iter().map(|d| d.stats().sdo_requests).sum::<u64>(), 2 * 25);

    // The boot-up on the wire, up to the first cycle that commands motion, as a fixture readable
    // by python-can (drivers/tests/fixtures/can/boot_two_sim_drives.log); the run is deterministic.
    let text = String::from_utf8(rig.log.writer().clone()).unwrap();
    let moving = frames
        .iter()
        .position(|(_, f)| f.id() == 0x201 && canopen::decode_rpdo1(f).is_ok_and(|p| p.target_velocity != 0))
        .unwrap();
    let boot: String = text.lines().take(moving + 1).map(|l| format!("{l}\n")).collect();
    let fixture =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/can/boot_two_sim_drives.log");
    if std::env::var("SANG_WRITE_FIXTURES").is_ok_and(|v| v == "1") {
        std::fs::write(&fixture, &boot).unwrap();
    }
    assert!(
        std::fs::read_to_string(&fixture).unwrap_or_default() == boot,
        "{} differs from this boot",
        fixture.display()
    );
}

/// Runs a boot with `inject` applied to the right drive before power-on, for 80 cycles of "go";
/// checks that it failed and that not one PDO (nor SYNC) was sent and no drive moved.
fn failed_boot(inject: impl FnOnce(&mut SimDrive)) -> (Rig, BootError) {
    let mut rig = Rig::new(BaseConfig::default());
    inject(&mut rig.drives[RIGHT]);
    let s = rig.run(80, go());
    assert_ne!(s.stop_flags & STOP_BOOT, 0, "{s:?}");
    assert_ne!(s.stop_flags & STOP_BOOTING, 0, "{s:?}");
    assert!(!rig.master.started());
    let Some(StopCause::BootFailed { error }) = rig.master.cause() else {
        panic!("cause {:?}", rig.master.cause())
    };
    assert_eq!(rig.master.boot(RIGHT).error(), Some(error));
    assert_eq!(rig.pdos_sent(), 0, "no PDO and no SYNC was ever sent");
    assert!(rig.frames().iter().all(|(_, f)| !(f.id() == 0 && f.data()[0] == 0x01)), "no NMT start");
    for d in &rig.drives {
        assert_ne!(d.nmt_state(), NmtState::Operational);
        assert_eq!((d.velocity(), d.target_velocity(), d.stats().velocity_rpdos), (0.0, 0, 0));
    }
    assert!(s.drives.iter().all(|d| d.target_velocity == 0));
    (rig, error)
}

#[test]
fn an_sdo_timeout_fails_the_boot_and_no_wheel_is_ever_commanded() {
    let (_, e) = failed_boot(|d| d.set_sdo_silent(true));
    assert_eq!(
        e,
        BootError::Sdo(SdoError::Timeout {
            node: 2,
            dir: Direction::Upload,
            index: 0x1000,
            sub: 0,
            ticks: 3
        })
    );
    assert_eq!(
        e.to_string(),
        "boot: node 2: SDO read of 0x1000:00 timed out after 3 cycles without an answer"
    );
}

#[test]
fn an_sdo_abort_fails_the_boot_with_the_object_and_code() {
    let (rig, e) = failed_boot(|d| d.set_sdo_abort(Some((0x1A00, 2, AbortCode::NOT_MAPPABLE))));
    assert_eq!(
        e,
        BootError::Sdo(SdoError::Abort {
            node: 2,
            dir: Direction::Download,
            index: 0x1A00,
            sub: 2,
            code: AbortCode::NOT_MAPPABLE
        })
    );
    assert!(e.to_string().contains("0x1a00:02"), "{e}");
    assert!(e.to_string().contains("0x06040041 (object cannot be mapped to the PDO)"), "{e}");
    assert_eq!(e.node(), 2);
    // The left drive was configured fully but, like the right one, never started.
    assert!(rig.master.boot(LEFT).ready());
}

#[test]
fn a_drive_that_is_not_cia_402_is_never_configured() {
    let (rig, e) = failed_boot(|d| d.set_device_type(0x0000_0191));
    assert_eq!(e, BootError::WrongDeviceType { node: 2, found: 0x191 });
    assert!(e.to_string().contains("profile 401, not CiA 402"), "{e}");
    assert_eq!(rig.drives[RIGHT].stats().sdo_writes, 0, "nothing was written to it");
}

#[test]
fn a_missing_boot_up_message_fails_the_boot() {
    let (_, e) = failed_boot(|d| d.set_never_boots(true));
    assert_eq!(e, BootError::BootUpMissing { node: 2, cycles: 20 });
    assert!(e.to_string().starts_with("node 2: no boot-up message within 20 cycles"));
}

#[test]
fn a_failed_boot_is_retried_on_request_and_then_drives() {
    let (mut rig, _) = failed_boot(|d| d.set_sdo_silent(true));
    rig.drives[RIGHT].set_sdo_silent(false);
    rig.master.request_reset();
    let s = rig.run(40, go());
    assert_eq!(s.stop_flags, 0, "{s:?}");
    assert!(rig.drives.iter().all(|d| d.state() == State::OperationEnabled));
}

#[test]
fn a_drive_that_reboots_while_driving_stops_the_base_and_is_configured_again() {
    let mut rig = Rig::new(BaseConfig::default());
    rig.run(40, go());
    assert_eq!(rig.last.stop_flags, 0);
    // Something else on the bus resets the left drive's communication.
    rig.bus.port(3).send(&canopen::encode_nmt(canopen::NmtCommand::ResetCommunication, 1)).unwrap();
    let s = rig.run(2, go());
    assert_ne!(s.stop_flags & STOP_BOOT, 0, "{s:?}");
    assert_eq!(rig.master.cause(), Some(StopCause::DriveRebooted { node: 1 }));
    assert_eq!(s.drives[RIGHT].target_velocity, 0, "the other wheel stops too");
    let s = rig.run(30, go());
    assert!(s.drives[LEFT].configured, "configured again");
    assert_eq!(rig.drives[LEFT].dictionary().get(0x6060, 0), 3);
    assert_ne!(s.stop_flags & STOP_BOOT, 0, "latched until reset");
    rig.master.request_reset();
    let s = rig.run(6, go());
    assert_eq!(s.stop_flags, 0, "{s:?}");
    assert_eq!(s.counters.drive_reboots, 1);
}

#[test]
fn a_drive_whose_tpdos_fall_silent_stops_the_base_at_the_first_unanswered_sync() {
    let mut rig = Rig::new(BaseConfig::default());
    rig.run(40, go());
    assert_eq!(rig.last.stop_flags, 0);
    assert_eq!(rig.last.counters.stale_cycles, 0, "a healthy run is never stale");
    // Between cycles the right drive's process data goes silent (its heartbeats go on). This
    // cycle reads the TPDO1 that answered the previous SYNC, so nothing is known yet; its own
    // SYNC goes unanswered.
    rig.drives[RIGHT].set_tpdo_silent(true);
    let s = rig.cycle(go());
    assert_eq!(s.stop_flags, 0, "{s:?}");
    let unanswered_sync_at = TICK * (rig.tick as u32 - 10);
    // The next cycle, the first that can know, stops both wheels.
    let s = rig.cycle(go());
    let stopped_at = TICK * (rig.tick as u32 - 10);
    assert_eq!(stopped_at - unanswered_sync_at, Duration::from_millis(100), "one cycle");
    assert_ne!(s.stop_flags & STOP_PDO_STALE, 0, "{s:?}");
    assert_eq!(
        s.stop_flags & STOP_HEARTBEAT_LOST,
        0,
        "heartbeats go on: the heartbeat check alone would not stop"
    );
    assert_eq!([s.drives[LEFT].target_velocity, s.drives[RIGHT].target_velocity], [0, 0]);
    assert_eq!(rig.master.cause(), Some(StopCause::PdoStale { node: 2 }));
    // On the wire: both RPDO1s of that cycle carry target 0.
    let zero: Vec<u32> = rig
        .frames()
        .iter()
        .filter(|(t, f)| *t == stopped_at && matches!(canopen::classify(f.id()), Service::Rpdo1(_)))
        .map(|(_, f)| {
            assert_eq!(canopen::decode_rpdo1(f).unwrap().target_velocity, 0);
            f.id()
        })
        .collect();
    assert_eq!(zero, vec![0x201, 0x202]);
    let s = rig.run(5, go());
    assert_ne!(s.stop_flags & STOP_PDO_STALE, 0);
    assert!(rig.drives.iter().all(|d| d.velocity() == 0.0));
    assert_eq!(s.counters.stale_cycles, 6);
    // It answers again: the stop clears by itself (not latched) and the base re-enables.
    rig.drives[RIGHT].set_tpdo_silent(false);
    let s = rig.run(6, go());
    assert_eq!(s.stop_flags, 0, "{s:?}");
    assert_eq!(
        s.counters.stale_cycles, 7,
        "the cycle after the fault cleared still found the last SYNC unanswered"
    );
}
