//! CAN building blocks: frame type, CANopen codecs, CiA 402 state machine, in-memory bus, candump
//! format.

use std::time::Duration;

use proptest::prelude::*;
use sang_drivers::can::candump::{self, parse_line, write_line, CandumpWriter, ParseError};
use sang_drivers::can::canopen::{self, DecodeError, Emcy, NmtCommand, NmtState, Rpdo1, Service, Tpdo1};
use sang_drivers::can::cia402::{self, Command, Goal, State};
use sang_drivers::can::frame::{FrameError, ERR_CLASS_BUSOFF};
use sang_drivers::can::{BusError, CanBus, CanFrame, MemBus};

#[test]
fn frame_limits_are_typed_errors() {
    assert_eq!(CanFrame::new(0x800, &[]), Err(FrameError::IdOutOfRange { id: 0x800, bits: 11 }));
    assert_eq!(CanFrame::new(0x100, &[0; 9]), Err(FrameError::TooLong { len: 9 }));
    assert!(CanFrame::new_extended(0x1FFF_FFFF, &[1]).is_ok());
    assert!(CanFrame::new_extended(0x2000_0000, &[1]).is_err());
    assert_eq!(std::mem::size_of::<CanFrame>(), 16);
}

#[test]
fn cob_ids_follow_the_predefined_connection_set() {
    assert_eq!(canopen::encode_rpdo1(3, &Rpdo1::default()).id(), 0x203);
    assert_eq!(canopen::encode_tpdo1(3, &Tpdo1::default()).id(), 0x183);
    assert_eq!(canopen::encode_tpdo2(3, 0).id(), 0x283);
    assert_eq!(canopen::encode_heartbeat(3, NmtState::Operational).id(), 0x703);
    assert_eq!(canopen::encode_emcy(3, &Emcy::default()).id(), 0x083);
    assert_eq!(canopen::encode_sync().id(), 0x080);
    assert_eq!(canopen::encode_nmt(NmtCommand::Start, 0).data(), &[0x01, 0x00]);
    assert_eq!(canopen::classify(0x080), Service::Sync);
    assert_eq!(canopen::classify(0x081), Service::Emcy(1));
    assert_eq!(canopen::classify(0x000), Service::Nmt);
    assert_eq!(canopen::classify(0x77F), Service::Heartbeat(127));
    assert_eq!(canopen::classify(0x383), Service::Other);
    assert_eq!(canopen::classify(0x1_0000), Service::Other);
}

#[test]
fn decoders_check_lengths() {
    let f = CanFrame::new(0x181, &[0x37, 0x02, 1, 2]).unwrap();
    assert_eq!(canopen::decode_tpdo1(&f), Err(DecodeError::BadLength { cob_id: 0x181, len: 4, expected: 6 }));
    let hb = CanFrame::new(0x701, &[0x42]).unwrap();
    assert_eq!(canopen::decode_heartbeat(&hb), Err(DecodeError::BadNmtState(0x42)));
    let rtr = CanFrame::new_remote(0x701, 1).unwrap();
    assert_eq!(canopen::decode_heartbeat(&rtr), Err(DecodeError::NotCanopen));
    let nmt = CanFrame::new(0x000, &[0x33, 0]).unwrap();
    assert_eq!(canopen::decode_nmt(&nmt), Err(DecodeError::BadNmtCommand(0x33)));
}

proptest! {
    #[test]
    fn pdo_and_emcy_round_trip(node in 1u8..=127, cw: u16, tv: i32, sw: u16, va: i32, pos: i32, code: u16, reg: u8, vendor: [u8; 5]) {
        let r = Rpdo1 { controlword: cw, target_velocity: tv };
        prop_assert_eq!(canopen::decode_rpdo1(&canopen::encode_rpdo1(node, &r)), Ok(r));
        let t = Tpdo1 { statusword: sw, velocity_actual: va };
        prop_assert_eq!(canopen::decode_tpdo1(&canopen::encode_tpdo1(node, &t)), Ok(t));
        prop_assert_eq!(canopen::decode_tpdo2(&canopen::encode_tpdo2(node, pos)), Ok(pos));
        let e = Emcy { code, register: reg, vendor };
        prop_assert_eq!(canopen::decode_emcy(&canopen::encode_emcy(node, &e)), Ok(e));
    }

    #[test]
    fn candump_lines_round_trip(id in 0u32..=0x7FF, ext_id in 0u32..=0x1FFF_FFFF, data in proptest::collection::vec(any::<u8>(), 0..=8), secs in 0u64..10_000_000_000, us in 0u32..1_000_000, kind in 0u8..3) {
        let f = match kind {
            0 => CanFrame::new(id as u16, &data).unwrap(),
            1 => CanFrame::new_extended(ext_id, &data).unwrap(),
            _ => CanFrame::new_remote(id as u16, data.len() as u8).unwrap(),
        };
        let t = Duration::new(secs, us * 1000);
        let mut out = Vec::new();
        write_line(&mut out, t, "can0", &f).unwrap();
        let line = String::from_utf8(out).unwrap();
        let e = parse_line(&line).unwrap();
        prop_assert_eq!(e.time, t);
        prop_assert_eq!(e.iface, "can0");
        prop_assert_eq!(e.frame, f);
    }

    #[test]
    fn candump_parser_never_panics(s in "\\PC*") {
        let _ = parse_line(&s);
    }
}

#[test]
fn candump_format_matches_can_utils() {
    let mut out = Vec::new();
    let f = canopen::encode_rpdo1(1, &Rpdo1 { controlword: 0x000F, target_velocity: 1000 });
    write_line(&mut out, Duration::from_micros(1_300_000), "can0", &f).unwrap();
    write_line(&mut out, Duration::from_micros(1_300_001), "can0", &canopen::encode_sync()).unwrap();
    let err = CanFrame::new_error(ERR_CLASS_BUSOFF, &[0; 8]).unwrap();
    write_line(&mut out, Duration::from_secs(2), "can0", &err).unwrap();
    let text = String::from_utf8(out).unwrap();
    assert_eq!(
        text,
        "(0000000001.300000) can0 201#0F00E8030000\n(0000000001.300001) can0 080#\n\
         (0000000002.000000) can0 20000040#0000000000000000\n"
    );
    let back = parse_line("(0000000002.000000) can0 20000040#0000000000000000").unwrap();
    assert!(back.frame.is_error());
    assert_eq!(back.frame.id(), ERR_CLASS_BUSOFF);
    // python-can's writer appends a direction; the parser accepts it.
    assert!(parse_line("(1.5) vcan0 201#0F00 T").is_ok());
    assert_eq!(parse_line("(1.5) can0 201#0F0").unwrap_err(), ParseError::BadData);
    assert_eq!(parse_line("1.5 can0 201#00").unwrap_err(), ParseError::BadTimestamp);
    assert_eq!(parse_line("(1.5) can0 801#00").unwrap_err(), ParseError::BadId);
    assert_eq!(parse_line("(1.5) can0").unwrap_err(), ParseError::MissingField);
}

#[test]
fn candump_writer_counts_failed_writes() {
    let mut buf = [0u8; 40];
    let mut w = CandumpWriter::new(std::io::Cursor::new(&mut buf[..]), "can0");
    for _ in 0..3 {
        w.log(&canopen::encode_sync());
    }
    assert_eq!(w.lines(), 1);
    assert_eq!(w.write_errors(), 2);
    assert_eq!(candump::MAX_IFACE_LEN, 15);
}

#[test]
fn statusword_decodes_every_state() {
    for s in [
        State::NotReadyToSwitchOn,
        State::SwitchOnDisabled,
        State::ReadyToSwitchOn,
        State::SwitchedOn,
        State::OperationEnabled,
        State::QuickStopActive,
        State::FaultReactionActive,
        State::Fault,
    ] {
        let sw = s.statusword_bits() | cia402::SW_REMOTE | cia402::SW_TARGET_REACHED | 0x0080;
        assert_eq!(State::from_statusword(sw), Some(s), "{s:?} {sw:#06x}");
    }
    assert_eq!(State::from_statusword(0x0001), None);
}

#[test]
fn master_controlwords_walk_a_drive_to_operation_enabled() {
    let mut s = State::SwitchOnDisabled;
    let mut seen = Vec::new();
    for tick in 0..5 {
        let cw = cia402::next_controlword(s, Goal::Enable, tick);
        seen.push(cw);
        s = cia402::transition(s, Command::from_controlword(cw), false);
    }
    assert_eq!(s, State::OperationEnabled);
    assert_eq!(&seen[..3], &[cia402::CW_SHUTDOWN, cia402::CW_SWITCH_ON, cia402::CW_ENABLE_OPERATION]);
    // Quick stop and back.
    s = cia402::transition(s, Command::from_controlword(cia402::CW_QUICK_STOP), false);
    assert_eq!(s, State::QuickStopActive);
    s = cia402::transition(s, Command::from_controlword(cia402::CW_ENABLE_OPERATION), false);
    assert_eq!(s, State::OperationEnabled);
    // A fault needs a rising edge of bit 7.
    let f = State::Fault;
    assert_eq!(cia402::transition(f, Command::FaultReset, false), State::Fault);
    assert_eq!(cia402::transition(f, Command::FaultReset, true), State::SwitchOnDisabled);
    assert_eq!(cia402::next_controlword(f, Goal::FaultReset, 0), 0x0000);
    assert_eq!(cia402::next_controlword(f, Goal::FaultReset, 1), 0x0080);
    assert_eq!(cia402::next_controlword(State::OperationEnabled, Goal::QuickStop, 0), cia402::CW_QUICK_STOP);
}

#[test]
fn mem_bus_broadcasts_counts_overruns_and_goes_bus_off() {
    let mut bus = MemBus::new(3, 2);
    let f = canopen::encode_sync();
    for _ in 0..3 {
        bus.port(0).send(&f).unwrap();
    }
    assert_eq!(bus.stats(1).overruns, 1);
    assert_eq!(bus.port(1).try_recv(), Ok(Some(f)));
    assert_eq!(bus.port(2).try_recv(), Ok(Some(f)));
    assert_eq!(bus.port(0).try_recv(), Ok(None), "no loopback to the sender");
    bus.set_bus_off(true);
    assert_eq!(bus.port(1).send(&f), Err(BusError::BusOff));
    assert_eq!(bus.port(1).try_recv(), Err(BusError::BusOff));
    bus.set_bus_off(false);
    assert_eq!(bus.port(1).try_recv(), Ok(None), "queued frames are lost at bus-off");
}
