//! The memory layout the emulated ESC and its SII agree on (fixed by the EtherCAT contract of
//! the `ecatsub`/`ecatmain` branches): registers 0x0000-0x0FFF, process RAM 0x1000-0x2FFF.

/// Register space plus 8 KiB process RAM.
pub const MEM_LEN: usize = 0x3000;
/// SM0: mailbox MainDevice -> SubDevice.
pub const MBX_OUT_START: u16 = 0x1000;
/// SM1: mailbox SubDevice -> MainDevice.
pub const MBX_IN_START: u16 = 0x1080;
pub const MBX_LEN: u16 = 128;
/// SM2: outputs (RxPDO), 3-buffer.
pub const OUTPUTS_START: u16 = 0x1100;
/// SM3: inputs (TxPDO), 3-buffer.
pub const INPUTS_START: u16 = 0x1180;
/// The most process data either direction can carry (SM2 ends where SM3 starts).
pub const MAX_PDO_BYTES: usize = (INPUTS_START - OUTPUTS_START) as usize;

/// SM control bytes (ETG.1000.4 Table 58): mode (bits 0-1: 0 buffered, 2 mailbox), direction
/// (bits 2-3: 0 MainDevice reads, 1 MainDevice writes), bit 5 PDI event, bit 6 watchdog.
pub const SM_CONTROL_MBX_OUT: u8 = 0x26;
pub const SM_CONTROL_MBX_IN: u8 = 0x22;
pub const SM_CONTROL_OUTPUTS: u8 = 0x64;
pub const SM_CONTROL_INPUTS: u8 = 0x20;
