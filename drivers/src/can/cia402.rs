//! The CiA 402 (IEC 61800-7-201) power drive state machine: statusword decoding, controlword commands,
//! the drive-side transitions (used by the simulated drive) and the master-side choice of the next
//! controlword that walks a drive to Operation Enabled.

/// Statusword bit 0: ready to switch on.
pub const SW_READY_TO_SWITCH_ON: u16 = 1 << 0;
/// Statusword bit 1: switched on.
pub const SW_SWITCHED_ON: u16 = 1 << 1;
/// Statusword bit 2: operation enabled.
pub const SW_OPERATION_ENABLED: u16 = 1 << 2;
/// Statusword bit 3: fault.
pub const SW_FAULT: u16 = 1 << 3;
/// Statusword bit 4: voltage enabled.
pub const SW_VOLTAGE_ENABLED: u16 = 1 << 4;
/// Statusword bit 5: quick stop (active low: 0 = quick stop active).
pub const SW_QUICK_STOP: u16 = 1 << 5;
/// Statusword bit 6: switch on disabled.
pub const SW_SWITCH_ON_DISABLED: u16 = 1 << 6;
/// Statusword bit 9: remote (controlled over the bus).
pub const SW_REMOTE: u16 = 1 << 9;
/// Statusword bit 10: target reached.
pub const SW_TARGET_REACHED: u16 = 1 << 10;

/// Controlword: shutdown (-> Ready to switch on).
pub const CW_SHUTDOWN: u16 = 0x0006;
/// Controlword: switch on (-> Switched on).
pub const CW_SWITCH_ON: u16 = 0x0007;
/// Controlword: switch on + enable operation (-> Operation enabled).
pub const CW_ENABLE_OPERATION: u16 = 0x000F;
/// Controlword: disable voltage (-> Switch on disabled).
pub const CW_DISABLE_VOLTAGE: u16 = 0x0000;
/// Controlword: quick stop (bit 2 low with bit 1 high).
pub const CW_QUICK_STOP: u16 = 0x0002;
/// Controlword bit 7: fault reset (acts on the rising edge).
pub const CW_FAULT_RESET: u16 = 0x0080;

/// The states of the CiA 402 drive state machine.
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum State {
    /// Initialising; not reported on the bus by a conforming drive except right after power-on.
    #[default]
    NotReadyToSwitchOn = 0,
    /// Power stage off, waiting for "shutdown".
    SwitchOnDisabled = 1,
    /// Waiting for "switch on".
    ReadyToSwitchOn = 2,
    /// Power stage on, motor not controlled.
    SwitchedOn = 3,
    /// Motor follows the set point.
    OperationEnabled = 4,
    /// Decelerating / held at zero by the quick-stop function.
    QuickStopActive = 5,
    /// A fault was detected; the fault reaction is running.
    FaultReactionActive = 6,
    /// Fault; needs a fault reset.
    Fault = 7,
}

impl State {
    /// Decodes a statusword; `None` for bit patterns the standard does not define.
    pub fn from_statusword(sw: u16) -> Option<Self> {
        Some(match (sw & 0x4F, sw & 0x6F) {
            (0x00, _) => Self::NotReadyToSwitchOn,
            (0x40, _) => Self::SwitchOnDisabled,
            (0x0F, _) => Self::FaultReactionActive,
            (0x08, _) => Self::Fault,
            (_, 0x21) => Self::ReadyToSwitchOn,
            (_, 0x23) => Self::SwitchedOn,
            (_, 0x27) => Self::OperationEnabled,
            (_, 0x07) => Self::QuickStopActive,
            _ => return None,
        })
    }

    /// The state bits of the statusword (bits 0-3, 5, 6; plus voltage enabled where the power stage is
    /// live).
    pub fn statusword_bits(self) -> u16 {
        match self {
            Self::NotReadyToSwitchOn => 0x0000,
            Self::SwitchOnDisabled => 0x0040,
            Self::ReadyToSwitchOn => 0x0021 | SW_VOLTAGE_ENABLED,
            Self::SwitchedOn => 0x0023 | SW_VOLTAGE_ENABLED,
            Self::OperationEnabled => 0x0027 | SW_VOLTAGE_ENABLED,
            Self::QuickStopActive => 0x0007 | SW_VOLTAGE_ENABLED,
            Self::FaultReactionActive => 0x000F | SW_VOLTAGE_ENABLED,
            Self::Fault => 0x0008,
        }
    }

    /// May the motor follow a non-zero set point in this state?
    pub fn is_enabled(self) -> bool {
        self == Self::OperationEnabled
    }

    /// Fault or fault reaction?
    pub fn is_fault(self) -> bool {
        matches!(self, Self::Fault | Self::FaultReactionActive)
    }
}

/// A controlword decoded into the device control command it encodes (CiA 402 table 31).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// Shutdown.
    Shutdown,
    /// Switch on.
    SwitchOn,
    /// Switch on + enable operation.
    EnableOperation,
    /// Disable operation (same bits as switch on; context decides).
    DisableOperation,
    /// Disable voltage.
    DisableVoltage,
    /// Quick stop.
    QuickStop,
    /// Fault reset (bit 7; edge-triggered by the caller).
    FaultReset,
}

impl Command {
    /// Decodes the command bits (0-3, 7) of a controlword.
    pub fn from_controlword(cw: u16) -> Self {
        if cw & CW_FAULT_RESET != 0 {
            return Self::FaultReset;
        }
        if cw & 0x02 == 0 {
            return Self::DisableVoltage;
        }
        if cw & 0x04 == 0 {
            return Self::QuickStop;
        }
        match cw & 0x0F {
            0x06 | 0x0E => Self::Shutdown,
            0x07 => Self::SwitchOn,
            0x0F => Self::EnableOperation,
            _ => Self::Shutdown,
        }
    }
}

/// Drive-side transition: the state after `cmd` in `state` (transitions 2-12, 15, 16; quick-stop option
/// code 6: stay in Quick Stop Active after stopping, so "enable operation" resumes).
/// Internal transitions (0, 1, 13, 14) are the drive's own business.
pub fn transition(state: State, cmd: Command, fault_reset_edge: bool) -> State {
    use Command as C;
    use State as S;
    match (state, cmd) {
        (S::Fault, C::FaultReset) if fault_reset_edge => S::SwitchOnDisabled,
        (S::Fault | S::FaultReactionActive | S::NotReadyToSwitchOn, _) => state,
        (S::SwitchOnDisabled, C::Shutdown) => S::ReadyToSwitchOn,
        (S::ReadyToSwitchOn, C::SwitchOn | C::DisableOperation | C::EnableOperation) => S::SwitchedOn,
        (S::ReadyToSwitchOn, C::DisableVoltage | C::QuickStop) => S::SwitchOnDisabled,
        (S::SwitchedOn, C::EnableOperation) => S::OperationEnabled,
        (S::SwitchedOn, C::Shutdown) => S::ReadyToSwitchOn,
        (S::SwitchedOn, C::DisableVoltage | C::QuickStop) => S::SwitchOnDisabled,
        (S::OperationEnabled, C::SwitchOn | C::DisableOperation) => S::SwitchedOn,
        (S::OperationEnabled, C::Shutdown) => S::ReadyToSwitchOn,
        (S::OperationEnabled, C::DisableVoltage) => S::SwitchOnDisabled,
        (S::OperationEnabled, C::QuickStop) => S::QuickStopActive,
        (S::QuickStopActive, C::EnableOperation) => S::OperationEnabled,
        (S::QuickStopActive, C::DisableVoltage) => S::SwitchOnDisabled,
        _ => state,
    }
}

/// What the master wants a drive to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Goal {
    /// Walk to Operation Enabled and follow the set point.
    Enable,
    /// Quick stop: from Operation Enabled to Quick Stop Active (motor braked to zero and held).
    QuickStop,
    /// Power stage off.
    Disable,
    /// Clear a fault (alternates 0x0000 / 0x0080 to produce the rising edge), then walk to enabled.
    FaultReset,
}

/// Master side: the next controlword for a drive reported in `state`, towards `goal`. `tick` is a
/// cycle counter whose parity makes the fault-reset rising edge.
pub fn next_controlword(state: State, goal: Goal, tick: u64) -> u16 {
    use State as S;
    match goal {
        Goal::Disable => CW_DISABLE_VOLTAGE,
        Goal::QuickStop => match state {
            S::Fault | S::FaultReactionActive | S::NotReadyToSwitchOn => CW_DISABLE_VOLTAGE,
            _ => CW_QUICK_STOP,
        },
        Goal::Enable | Goal::FaultReset => match state {
            S::Fault if goal == Goal::FaultReset => {
                if tick.is_multiple_of(2) {
                    CW_DISABLE_VOLTAGE
                } else {
                    CW_FAULT_RESET
                }
            }
            S::Fault | S::FaultReactionActive | S::NotReadyToSwitchOn => CW_DISABLE_VOLTAGE,
            S::SwitchOnDisabled => CW_SHUTDOWN,
            S::ReadyToSwitchOn => CW_SWITCH_ON,
            S::SwitchedOn | S::OperationEnabled | S::QuickStopActive => CW_ENABLE_OPERATION,
        },
    }
}
