//! The EtherCAT SubDevice controller (ESC) as ETG.1000.4 describes its memory: registers
//! 0x0000-0x0FFF, process RAM from 0x1000, sync managers guarding the mailbox and process-data
//! buffers, FMMUs mapping the logical address space, the SII EEPROM interface, the AL
//! control/status registers, the distributed-clock registers and the sync-manager watchdog.
//!
//! [`Esc::process`] is a pure function of (state, frame bytes, time): it checks the frame
//! ([`crate::frame::Datagrams::parse`]), executes every datagram in order with the working
//! counter rules of ETG.1000.4 (read +1, write +1, read-write +1 read / +2 write; ARMW/FRMW
//! +1 for the addressed read or each other SubDevice's write), increments the position of
//! auto-increment and broadcast datagrams, sets the locally administered bit of the source MAC
//! (what an ESC does on port 0, and how a MainDevice tells its own frame from the answer) and
//! leaves the answer in the same buffer. No I/O, no clock, no allocation per frame.
//!
//! A datagram the ESC does not serve (an address beyond memory, a buffer its sync manager
//! guards: a full mailbox written, an empty one read) is left unchanged and its working counter
//! not incremented: the MainDevice sees a wrong working counter. Everything refused is counted
//! in [`EscCounters`].
//!
//! Departures, documented: the 3-buffer sync managers are one buffer (this "PDI" runs between
//! frames, never during one, so the MainDevice cannot see a torn buffer either way); FMMUs map
//! whole bytes (bit offsets are ignored); ESC interrupts (IRQ field, event registers) are not
//! emulated; the circulating bit is left as it came (this SubDevice never closes a ring).

use serde::Serialize;

use crate::frame::{Command, Datagrams, Header, Malformed, Span, ETH_HEADER_LEN, MAX_FRAME_LEN};
use crate::layout::*;

/// The AL states (ETG.1000.6 Table 9).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum AlState {
    Init = 1,
    PreOp = 2,
    Boot = 3,
    SafeOp = 4,
    Op = 8,
}

impl AlState {
    pub fn from_code(c: u8) -> Option<AlState> {
        Some(match c {
            1 => AlState::Init,
            2 => AlState::PreOp,
            3 => AlState::Boot,
            4 => AlState::SafeOp,
            8 => AlState::Op,
            _ => return None,
        })
    }
    /// Order of the states for "higher/lower" (BOOT sits beside PRE-OP).
    fn rank(self) -> u8 {
        match self {
            AlState::Init => 0,
            AlState::PreOp | AlState::Boot => 1,
            AlState::SafeOp => 2,
            AlState::Op => 3,
        }
    }
}

/// AL status codes (ETG.1000.6 Table 11) the emulator raises.
pub mod al_code {
    pub const NONE: u16 = 0x0000;
    pub const INVALID_STATE_CHANGE: u16 = 0x0011;
    pub const UNKNOWN_STATE: u16 = 0x0012;
    pub const BOOTSTRAP_NOT_SUPPORTED: u16 = 0x0013;
    pub const INVALID_MAILBOX_CONFIG: u16 = 0x0016;
    pub const SM_WATCHDOG: u16 = 0x001B;
    pub const INVALID_OUTPUT_CONFIG: u16 = 0x001D;
    pub const INVALID_INPUT_CONFIG: u16 = 0x001E;
}

/// Register addresses used here (ETG.1000.4 Table 31 and following).
pub mod reg {
    pub const TYPE: usize = 0x0000;
    pub const STATION_ADDRESS: usize = 0x0010;
    pub const DL_STATUS: usize = 0x0110;
    pub const AL_CONTROL: usize = 0x0120;
    pub const AL_STATUS: usize = 0x0130;
    pub const AL_STATUS_CODE: usize = 0x0134;
    pub const RX_ERROR_COUNTER: usize = 0x0300;
    pub const WATCHDOG_DIVIDER: usize = 0x0400;
    pub const SM_WATCHDOG_TIME: usize = 0x0420;
    pub const SM_WATCHDOG_STATUS: usize = 0x0440;
    pub const SM_WATCHDOG_COUNTER: usize = 0x0442;
    pub const SII_CONFIG: usize = 0x0500;
    pub const SII_CONTROL: usize = 0x0502;
    pub const SII_ADDRESS: usize = 0x0504;
    pub const SII_DATA: usize = 0x0508;
    pub const FMMU: usize = 0x0600;
    pub const SM: usize = 0x0800;
    pub const DC_PORT_TIMES: usize = 0x0900;
    pub const DC_SYSTEM_TIME: usize = 0x0910;
    pub const DC_RECEIVE_TIME: usize = 0x0918;
    pub const DC_SYSTEM_TIME_OFFSET: usize = 0x0920;
    pub const DC_SYNC_ACTIVATION: usize = 0x0981;
    pub const DC_START_TIME: usize = 0x0990;
    pub const DC_SYNC0_CYCLE: usize = 0x09A0;
}

/// Registers the MainDevice may write; everything else below 0x1000 is read-only (a write is
/// ignored, as on an ESC).
const WRITABLE: &[(usize, usize)] = &[
    (0x0010, 0x0012),
    (0x0100, 0x0104),
    (0x0120, 0x0122),
    (0x0200, 0x0204),
    (0x0400, 0x0402),
    (0x0410, 0x0412),
    (0x0420, 0x0422),
    (0x0500, 0x0501),
    (0x0502, 0x0510),
    (0x0600, 0x0630),
    (0x0800, 0x0820),
    (0x0920, 0x0936),
    (0x0980, 0x0982),
    (0x0990, 0x0998),
    (0x09A0, 0x09A8),
];

const FMMU_COUNT: usize = 3;
const SM_COUNT: usize = 4;
/// ESC type byte: no ETG-assigned type (an emulated ESC).
const ESC_TYPE: u8 = 0xC0;

/// What happens to a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Answered in place: send the buffer back.
    Reply,
    /// Not an EtherCAT frame (another EtherType): not ours, not answered.
    NotEthercat,
    /// Malformed: dropped, counted.
    Dropped(Malformed),
}

/// Why the AL state changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AlCause {
    Requested,
    /// The sync-manager watchdog expired (OP -> SAFE-OP with error 0x001B).
    Watchdog,
}

/// The application behind the ESC's process-data interface (the "PDI" side): here the drive.
pub trait Application {
    /// Bytes of the RxPDO image (SM2) and of the TxPDO image (SM3) as currently mapped.
    fn output_len(&self) -> usize;
    fn input_len(&self) -> usize;
    /// A complete mailbox request; writes the answer into `response`, returns its length (0:
    /// no answer).
    fn mailbox(&mut self, al: AlState, request: &[u8], response: &mut [u8]) -> usize;
    /// The SM2 buffer was written completely (the MainDevice's outputs of this cycle).
    fn outputs(&mut self, al: AlState, data: &[u8], now_ns: u64);
    /// Fills the SM3 buffer (the inputs the MainDevice reads next).
    fn inputs(&mut self, al: AlState, out: &mut [u8]);
    fn al_changed(&mut self, from: AlState, to: AlState, cause: AlCause);
    /// Time passed (the application's own clock, e.g. real-time integration); `sync0` is the
    /// SYNC0 grid when the MainDevice activated it.
    fn poll(&mut self, al: AlState, now_ns: u64, sync0: Option<Sync0>);
}

/// The SYNC0 pulse grid on the caller's clock (ETG.1000.4 DC sync: start time 0x0990 and
/// cycle 0x09A0 in system time, active when 0x0981 bits 0 and 1 are set).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sync0 {
    /// A pulse time [ns, on the clock `process`/`poll` are given].
    pub first_ns: u64,
    pub cycle_ns: u64,
}

/// Frames and datagrams counted by the ESC.
#[derive(Debug, Clone, Default, Serialize)]
pub struct EscCounters {
    pub frames: u64,
    pub replies: u64,
    pub not_ethercat: u64,
    pub malformed_length: u64,
    pub malformed_header_type: u64,
    pub malformed_header_length: u64,
    pub malformed_datagram_length: u64,
    /// Datagrams per command code 0..=14.
    pub datagrams: [u64; 15],
    /// Reserved command codes (left unprocessed).
    pub unknown_command: u64,
    /// Datagrams (or FMMU-mapped parts) beyond the memory: not served.
    pub beyond_memory: u64,
    /// Accesses a sync manager refused (full mailbox written, empty mailbox read, a buffer
    /// accessed against its direction).
    pub sm_refused: u64,
    pub mailbox_requests: u64,
    /// Mailbox requests outside PRE-OP/SAFE-OP/OP, or whose answer found SM1 still full.
    pub mailbox_dropped: u64,
    pub outputs_written: u64,
    pub al_transitions: u64,
    pub al_refusals: u64,
    pub sii_reads: u64,
    pub sii_refused: u64,
    pub watchdog_expiries: u64,
}

impl EscCounters {
    pub fn malformed(&self) -> u64 {
        self.malformed_length
            + self.malformed_header_type
            + self.malformed_header_length
            + self.malformed_datagram_length
    }
}

#[derive(Debug, Clone, Copy)]
struct Sm {
    start: usize,
    len: usize,
    mailbox: bool,
    master_writes: bool,
    watchdog: bool,
    enabled: bool,
}

#[derive(Debug, Clone, Copy)]
struct Fmmu {
    logical: u32,
    len: usize,
    physical: usize,
    read: bool,
    write: bool,
    enabled: bool,
}

/// The ESC and the application behind it.
pub struct Esc<A: Application> {
    mem: Box<[u8]>,
    eeprom: Vec<u8>,
    sm_full: [bool; SM_COUNT],
    /// Local clock origin (the first time seen) and the last time seen [ns].
    t0_ns: Option<u64>,
    now_ns: u64,
    last_sm2_write_ns: u64,
    watchdog_expired: bool,
    pending_mailbox: bool,
    pending_outputs: bool,
    scratch: [u8; MAX_FRAME_LEN],
    pub app: A,
    pub counters: EscCounters,
}

fn le16(m: &[u8], a: usize) -> u16 {
    u16::from_le_bytes([m[a], m[a + 1]])
}

fn overlaps(a: usize, n: usize, b: usize, m: usize) -> bool {
    a < b + m && b < a + n
}

impl<A: Application> Esc<A> {
    /// An ESC after power-on: INIT, no station address, the SII loaded.
    pub fn new(app: A, eeprom: Vec<u8>) -> Esc<A> {
        let mut mem = vec![0u8; MEM_LEN].into_boxed_slice();
        mem[reg::TYPE] = ESC_TYPE;
        mem[0x0001] = 1; // revision
        mem[0x0002] = 1; // build
        mem[0x0004] = FMMU_COUNT as u8;
        mem[0x0005] = SM_COUNT as u8;
        mem[0x0006] = ((MEM_LEN - 0x1000) / 1024) as u8;
        mem[0x0007] = 0x03; // port 0 MII, ports 1-3 not implemented
                            // Features: DC supported (bit 2), 64-bit DC (3), enhanced DC sync activation (8).
        mem[0x0008..0x000A].copy_from_slice(&0x010Cu16.to_le_bytes());
        // DL status: PDI operational, PDI watchdog ok, link on port 0, communication on port
        // 0, ports 1-3 closed (loop).
        mem[reg::DL_STATUS..reg::DL_STATUS + 2].copy_from_slice(&0x5613u16.to_le_bytes());
        mem[reg::AL_STATUS] = AlState::Init as u8;
        // Default watchdog divider (100 us per unit) and SM watchdog (100 ms), ETG.1000.4.
        mem[reg::WATCHDOG_DIVIDER..reg::WATCHDOG_DIVIDER + 2]
            .copy_from_slice(&2498u16.to_le_bytes());
        mem[reg::SM_WATCHDOG_TIME..reg::SM_WATCHDOG_TIME + 2]
            .copy_from_slice(&1000u16.to_le_bytes());
        mem[reg::SM_WATCHDOG_STATUS] = 1;
        // SII: 8-byte reads (bit 6), owned by the MainDevice.
        mem[reg::SII_CONTROL] = 0x40;
        // Alias from the EEPROM (word 4).
        mem[0x0012] = eeprom.get(8).copied().unwrap_or(0);
        mem[0x0013] = eeprom.get(9).copied().unwrap_or(0);
        Esc {
            mem,
            eeprom,
            sm_full: [false; SM_COUNT],
            t0_ns: None,
            now_ns: 0,
            last_sm2_write_ns: 0,
            watchdog_expired: false,
            pending_mailbox: false,
            pending_outputs: false,
            scratch: [0; MAX_FRAME_LEN],
            app,
            counters: EscCounters::default(),
        }
    }

    pub fn al_state(&self) -> AlState {
        AlState::from_code(self.mem[reg::AL_STATUS] & 0x0F).unwrap_or(AlState::Init)
    }
    pub fn al_error(&self) -> bool {
        self.mem[reg::AL_STATUS] & 0x10 != 0
    }
    pub fn al_status_code(&self) -> u16 {
        le16(&self.mem, reg::AL_STATUS_CODE)
    }
    pub fn station_address(&self) -> u16 {
        le16(&self.mem, reg::STATION_ADDRESS)
    }
    /// A register or RAM byte, as the MainDevice would read it (no side effects).
    pub fn peek(&self, addr: usize) -> Option<u8> {
        self.mem.get(addr).copied()
    }

    /// The SM watchdog time [ns]: 0x0420 x (0x0400 + 2) x 40 ns; `None` when SM2 has no
    /// watchdog enabled or the time is 0 (disabled).
    pub fn sm_watchdog_ns(&self) -> Option<u64> {
        let sm = self.sm(2);
        let units = u64::from(le16(&self.mem, reg::SM_WATCHDOG_TIME));
        let div = u64::from(le16(&self.mem, reg::WATCHDOG_DIVIDER));
        (sm.enabled && sm.watchdog && units > 0).then(|| units * (div + 2) * 40)
    }

    fn local_time(&self) -> u64 {
        self.now_ns
            .saturating_sub(self.t0_ns.unwrap_or(self.now_ns))
    }

    /// When the SM2 buffer was last written completely (what feeds the watchdog) [ns].
    pub fn last_outputs_ns(&self) -> u64 {
        self.last_sm2_write_ns
    }

    /// DC system time: local time plus the offset the MainDevice wrote (0x0920).
    pub fn system_time(&self) -> u64 {
        let off = i64::from_le_bytes(
            self.mem[reg::DC_SYSTEM_TIME_OFFSET..reg::DC_SYSTEM_TIME_OFFSET + 8]
                .try_into()
                .unwrap(),
        );
        self.local_time().wrapping_add_signed(off)
    }

    fn sm(&self, n: usize) -> Sm {
        let a = reg::SM + 8 * n;
        let m = &self.mem;
        let control = m[a + 4];
        Sm {
            start: usize::from(le16(m, a)),
            len: usize::from(le16(m, a + 2)),
            mailbox: control & 0x03 == 0x02,
            master_writes: (control >> 2) & 0x03 == 0x01,
            watchdog: control & 0x40 != 0,
            enabled: m[a + 6] & 0x01 != 0,
        }
    }

    fn fmmu(&self, n: usize) -> Fmmu {
        let a = reg::FMMU + 16 * n;
        let m = &self.mem;
        Fmmu {
            logical: u32::from_le_bytes(m[a..a + 4].try_into().unwrap()),
            len: usize::from(le16(m, a + 4)),
            physical: usize::from(le16(m, a + 8)),
            read: m[a + 11] & 0x01 != 0,
            write: m[a + 11] & 0x02 != 0,
            enabled: m[a + 12] & 0x01 != 0,
        }
    }

    /// Advances time: the watchdog and the application's clock.
    pub fn poll(&mut self, now_ns: u64) {
        self.set_time(now_ns);
        self.check_watchdog();
        let al = self.al_state();
        let sync0 = self.sync0();
        self.app.poll(al, now_ns, sync0);
        self.refresh_inputs();
    }

    /// The SYNC0 grid, if active.
    pub fn sync0(&self) -> Option<Sync0> {
        let m = &self.mem;
        if m[reg::DC_SYNC_ACTIVATION] & 0x03 != 0x03 {
            return None;
        }
        let cycle = u64::from(u32::from_le_bytes(
            m[reg::DC_SYNC0_CYCLE..reg::DC_SYNC0_CYCLE + 4]
                .try_into()
                .unwrap(),
        ));
        let start = u64::from_le_bytes(
            m[reg::DC_START_TIME..reg::DC_START_TIME + 8]
                .try_into()
                .unwrap(),
        );
        if cycle == 0 {
            return None;
        }
        // The start time in system time, moved onto the caller's clock.
        let first = i128::from(self.now_ns) + i128::from(start) - i128::from(self.system_time());
        Some(Sync0 {
            first_ns: first.clamp(0, i128::from(u64::MAX)) as u64,
            cycle_ns: cycle,
        })
    }

    fn set_time(&mut self, now_ns: u64) {
        if self.t0_ns.is_none() {
            self.t0_ns = Some(now_ns);
            self.last_sm2_write_ns = now_ns;
        }
        self.now_ns = self.now_ns.max(now_ns);
    }

    fn check_watchdog(&mut self) {
        if self.al_state() != AlState::Op || self.watchdog_expired {
            return;
        }
        let Some(wd) = self.sm_watchdog_ns() else {
            return;
        };
        if self.now_ns.saturating_sub(self.last_sm2_write_ns) > wd {
            self.watchdog_expired = true;
            self.counters.watchdog_expiries += 1;
            self.mem[reg::SM_WATCHDOG_STATUS] = 0;
            let c = &mut self.mem[reg::SM_WATCHDOG_COUNTER];
            *c = c.saturating_add(1);
            self.enter(AlState::SafeOp, AlCause::Watchdog);
            self.refuse(al_code::SM_WATCHDOG);
        }
    }

    /// Processes one frame in place (`frame` holds exactly the received bytes).
    pub fn process(&mut self, frame: &mut [u8], now_ns: u64) -> Verdict {
        self.set_time(now_ns);
        self.check_watchdog();
        self.counters.frames += 1;
        if Datagrams::ethertype(frame) != Some(crate::frame::ETHERTYPE) {
            self.counters.not_ethercat += 1;
            return Verdict::NotEthercat;
        }
        let d = match Datagrams::parse(frame) {
            Ok(d) => d,
            Err(e) => {
                let c = &mut self.counters;
                match e {
                    Malformed::Length => c.malformed_length += 1,
                    Malformed::HeaderType => c.malformed_header_type += 1,
                    Malformed::HeaderLength => c.malformed_header_length += 1,
                    Malformed::DatagramLength => c.malformed_datagram_length += 1,
                }
                return Verdict::Dropped(e);
            }
        };
        for s in d.spans() {
            self.datagram(frame, s);
            self.after_datagram();
        }
        // Port 0 sets the locally administered bit of the source address.
        frame[ETH_HEADER_LEN - 8] |= 0x02;
        self.counters.replies += 1;
        Verdict::Reply
    }

    fn datagram(&mut self, frame: &mut [u8], s: &Span) {
        let h = Header::read(frame, s);
        let Some(cmd) = Command::from_code(h.code) else {
            self.counters.unknown_command += 1;
            return;
        };
        self.counters.datagrams[cmd.code() as usize] += 1;
        let data = s.data();
        let n = s.len;
        let mut wkc = 0u16;
        let ado = usize::from(h.ado);
        let me = self.station_address();
        let addressed_auto = h.adp == 0;
        let addressed_fixed = h.adp == me;
        use Command::*;
        match cmd {
            Nop => {}
            Aprd | Fprd | Brd => {
                let addressed = match cmd {
                    Aprd => addressed_auto,
                    Fprd => addressed_fixed,
                    _ => true,
                };
                if addressed && self.read_phys(ado, &mut frame[data.clone()], cmd == Brd) {
                    wkc += 1;
                }
            }
            Apwr | Fpwr | Bwr => {
                let addressed = match cmd {
                    Apwr => addressed_auto,
                    Fpwr => addressed_fixed,
                    _ => true,
                };
                if addressed {
                    self.scratch[..n].copy_from_slice(&frame[data.clone()]);
                    if self.write_scratch(ado, 0, n) {
                        wkc += 1;
                    }
                }
            }
            Aprw | Fprw | Brw => {
                let addressed = match cmd {
                    Aprw => addressed_auto,
                    Fprw => addressed_fixed,
                    _ => true,
                };
                if addressed {
                    self.scratch[..n].copy_from_slice(&frame[data.clone()]);
                    if self.read_phys(ado, &mut frame[data.clone()], cmd == Brw) {
                        wkc += 1;
                    }
                    if self.write_scratch(ado, 0, n) {
                        wkc += 2;
                    }
                }
            }
            Armw | Frmw => {
                let addressed = if cmd == Armw {
                    addressed_auto
                } else {
                    addressed_fixed
                };
                if addressed {
                    if self.read_phys(ado, &mut frame[data.clone()], false) {
                        wkc += 1;
                    }
                } else {
                    self.scratch[..n].copy_from_slice(&frame[data.clone()]);
                    if self.write_scratch(ado, 0, n) {
                        wkc += 1;
                    }
                }
            }
            Lrd | Lwr | Lrw => {
                wkc += self.logical(cmd, h.logical, frame, data.start, n);
            }
        }
        // Auto-increment and broadcast addressing: every SubDevice increments the position.
        if matches!(cmd, Aprd | Apwr | Aprw | Armw | Brd | Bwr | Brw) {
            frame[s.start + 2..s.start + 4].copy_from_slice(&h.adp.wrapping_add(1).to_le_bytes());
        }
        let w = s.wkc_at();
        let old = u16::from_le_bytes([frame[w], frame[w + 1]]);
        frame[w..w + 2].copy_from_slice(&old.wrapping_add(wkc).to_le_bytes());
    }

    /// LRD/LWR/LRW through the enabled FMMUs: the working counter of this SubDevice. Reads
    /// see the memory before this datagram's writes (the ESC processes on the fly); writes
    /// take the MainDevice's data, not what a read put into the datagram.
    fn logical(&mut self, cmd: Command, addr: u32, frame: &mut [u8], at: usize, n: usize) -> u16 {
        let (mut read, mut wrote) = (false, false);
        self.scratch[..n].copy_from_slice(&frame[at..at + n]);
        let lo = u64::from(addr);
        let hi = lo + n as u64;
        for write_pass in [false, true] {
            for i in 0..FMMU_COUNT {
                let f = self.fmmu(i);
                if !f.enabled || f.len == 0 {
                    continue;
                }
                let flo = u64::from(f.logical);
                let (a, b) = (lo.max(flo), hi.min(flo + f.len as u64));
                if a >= b {
                    continue;
                }
                let off = (a - lo) as usize;
                let len = (b - a) as usize;
                let phys = f.physical + (a - flo) as usize;
                if !write_pass && f.read && cmd != Command::Lwr {
                    read |= self.read_phys(phys, &mut frame[at + off..at + off + len], false);
                } else if write_pass && f.write && cmd != Command::Lrd {
                    wrote |= self.write_scratch(phys, off, len);
                }
            }
        }
        match cmd {
            Command::Lrd => u16::from(read),
            Command::Lwr => u16::from(wrote),
            _ => u16::from(read) + 2 * u16::from(wrote),
        }
    }

    /// Sync managers overlapping `[addr, addr + n)` in process RAM, each with whether this access
    /// is allowed.
    fn sm_allows(&self, addr: usize, n: usize, write: bool) -> bool {
        for i in 0..SM_COUNT {
            let sm = self.sm(i);
            if !sm.enabled || sm.len == 0 || !overlaps(addr, n, sm.start, sm.len) {
                continue;
            }
            let allowed = if sm.mailbox {
                if write {
                    sm.master_writes && !self.sm_full[i]
                } else {
                    !sm.master_writes && self.sm_full[i]
                }
            } else {
                // A buffer is written only by the MainDevice if it is an output buffer; both
                // kinds may be read.
                !write || sm.master_writes
            };
            if !allowed {
                return false;
            }
        }
        true
    }

    fn after_sm_access(&mut self, addr: usize, n: usize, write: bool) {
        for i in 0..SM_COUNT {
            let sm = self.sm(i);
            if !sm.enabled || sm.len == 0 || !overlaps(addr, n, sm.start, sm.len) {
                continue;
            }
            let last = sm.start + sm.len - 1;
            if !(addr <= last && last < addr + n) {
                continue;
            }
            if sm.mailbox {
                if write {
                    self.sm_full[i] = true;
                    self.pending_mailbox = true;
                } else {
                    self.sm_full[i] = false;
                }
            } else if write && sm.master_writes {
                self.pending_outputs = true;
                self.last_sm2_write_ns = self.now_ns;
                if self.watchdog_expired {
                    self.watchdog_expired = false;
                }
                self.mem[reg::SM_WATCHDOG_STATUS] = 1;
            }
        }
    }

    fn refresh_registers(&mut self, addr: usize, n: usize) {
        if overlaps(addr, n, reg::DC_SYSTEM_TIME, 8) {
            let t = self.system_time();
            self.mem[reg::DC_SYSTEM_TIME..reg::DC_SYSTEM_TIME + 8]
                .copy_from_slice(&t.to_le_bytes());
        }
        if overlaps(addr, n, reg::SM, 8 * SM_COUNT) {
            for i in 0..SM_COUNT {
                let sm = self.sm(i);
                let st = if sm.mailbox {
                    u8::from(self.sm_full[i]) << 3
                } else {
                    0
                };
                self.mem[reg::SM + 8 * i + 5] = st;
            }
        }
    }

    /// A physical read into `out` (OR-ed in for BRD/BRW); false if not served.
    fn read_phys(&mut self, addr: usize, out: &mut [u8], or: bool) -> bool {
        let n = out.len();
        if addr + n > MEM_LEN {
            self.counters.beyond_memory += 1;
            return false;
        }
        if addr + n > 0x1000 && !self.sm_allows(addr, n, false) {
            self.counters.sm_refused += 1;
            return false;
        }
        self.refresh_registers(addr, n);
        let src = &self.mem[addr..addr + n];
        if or {
            for (o, s) in out.iter_mut().zip(src) {
                *o |= *s;
            }
        } else {
            out.copy_from_slice(src);
        }
        if addr + n > 0x1000 {
            self.after_sm_access(addr, n, false);
        }
        true
    }

    /// A physical write of `scratch[off..off + n]`; false if not served.
    fn write_scratch(&mut self, addr: usize, off: usize, n: usize) -> bool {
        if addr + n > MEM_LEN {
            self.counters.beyond_memory += 1;
            return false;
        }
        if addr >= 0x1000 {
            if !self.sm_allows(addr, n, true) {
                self.counters.sm_refused += 1;
                return false;
            }
            self.mem[addr..addr + n].copy_from_slice(&self.scratch[off..off + n]);
            self.after_sm_access(addr, n, true);
            return true;
        }
        // Registers (possibly running on into RAM).
        let reg_end = (addr + n).min(0x1000);
        if addr + n > 0x1000 && !self.sm_allows(0x1000, addr + n - 0x1000, true) {
            self.counters.sm_refused += 1;
            return false;
        }
        for a in addr..reg_end {
            if WRITABLE.iter().any(|&(lo, hi)| (lo..hi).contains(&a)) && !is_sm_status(a) {
                self.mem[a] = self.scratch[off + a - addr];
            }
        }
        if addr + n > 0x1000 {
            let skip = off + 0x1000 - addr;
            self.mem[0x1000..addr + n].copy_from_slice(&self.scratch[skip..off + n]);
            self.after_sm_access(0x1000, addr + n - 0x1000, true);
        }
        self.register_side_effects(addr, n);
        true
    }

    fn register_side_effects(&mut self, addr: usize, n: usize) {
        if overlaps(addr, n, reg::AL_CONTROL, 2) {
            let v = le16(&self.mem, reg::AL_CONTROL);
            self.al_control(v);
        }
        if overlaps(addr, n, reg::SII_CONTROL, 2) {
            self.sii_command();
        }
        if overlaps(addr, n, reg::DC_PORT_TIMES, 4) {
            // A write to port 0's receive time latches the receive times of every port.
            let t = self.local_time();
            for p in 0..4 {
                let a = reg::DC_PORT_TIMES + 4 * p;
                self.mem[a..a + 4].copy_from_slice(&(t as u32).to_le_bytes());
            }
            self.mem[reg::DC_RECEIVE_TIME..reg::DC_RECEIVE_TIME + 8]
                .copy_from_slice(&t.to_le_bytes());
        }
        if overlaps(addr, n, reg::RX_ERROR_COUNTER, 0x14) {
            // A write clears the error counters.
            self.mem[reg::RX_ERROR_COUNTER..reg::RX_ERROR_COUNTER + 0x14].fill(0);
        }
        if overlaps(addr, n, reg::SM, 8 * SM_COUNT) {
            for i in 0..SM_COUNT {
                if !self.sm(i).enabled {
                    self.sm_full[i] = false;
                }
            }
        }
    }

    /// Counts a frame the link layer rejected before processing (a frame check error): the
    /// RX error counter of port 0 (0x0300 invalid frame counter), saturating like the ESC's.
    pub fn count_rx_error(&mut self) {
        let c = &mut self.mem[reg::RX_ERROR_COUNTER];
        *c = c.saturating_add(1);
    }

    fn sii_command(&mut self) {
        let hi = self.mem[reg::SII_CONTROL + 1];
        let pdi_owns = self.mem[reg::SII_CONFIG] & 0x01 != 0;
        // Bits 8-10: read, write, reload. Bits 6-7 are read-only (8-byte reads, 2-byte
        // addresses). Busy (15) never shows: the EEPROM answers at once.
        let mut status_hi = 0u8;
        if hi & 0x07 != 0 {
            if pdi_owns || hi & 0x07 != 0x01 {
                // Owned by the PDI, or a write/reload: this EEPROM is read-only to the bus.
                status_hi |= 0x20; // command error
                self.counters.sii_refused += 1;
            } else {
                let word = u32::from_le_bytes(
                    self.mem[reg::SII_ADDRESS..reg::SII_ADDRESS + 4]
                        .try_into()
                        .unwrap(),
                ) as usize;
                for i in 0..8 {
                    // An erased EEPROM reads 0xFF beyond its end.
                    let b = word
                        .checked_mul(2)
                        .and_then(|a| a.checked_add(i))
                        .and_then(|a| self.eeprom.get(a))
                        .copied()
                        .unwrap_or(0xFF);
                    self.mem[reg::SII_DATA + i] = b;
                }
                self.counters.sii_reads += 1;
            }
        }
        let lo = (self.mem[reg::SII_CONTROL] & 0x01) | 0x40;
        self.mem[reg::SII_CONTROL] = lo;
        self.mem[reg::SII_CONTROL + 1] = status_hi;
    }

    fn set_al(&mut self, state: AlState, error: bool) {
        self.mem[reg::AL_STATUS] = state as u8 | if error { 0x10 } else { 0 };
    }

    fn refuse(&mut self, code: u16) {
        let s = self.al_state();
        self.set_al(s, true);
        self.mem[reg::AL_STATUS_CODE..reg::AL_STATUS_CODE + 2].copy_from_slice(&code.to_le_bytes());
    }

    fn enter(&mut self, to: AlState, cause: AlCause) {
        let from = self.al_state();
        if from == to {
            return;
        }
        self.set_al(to, self.al_error());
        self.counters.al_transitions += 1;
        if to.rank() < AlState::PreOp.rank() {
            // Leaving the mailbox states: mailbox contents are discarded.
            self.sm_full = [false; SM_COUNT];
        }
        if to == AlState::Op {
            self.last_sm2_write_ns = self.now_ns;
            self.watchdog_expired = false;
            self.mem[reg::SM_WATCHDOG_STATUS] = 1;
        }
        self.app.al_changed(from, to, cause);
        self.refresh_inputs();
    }

    /// The AL control register was written: the state machine of ETG.1000.6 6.4.
    fn al_control(&mut self, v: u16) {
        let requested = (v & 0x0F) as u8;
        let ack = v & 0x10 != 0;
        let current = self.al_state();
        if self.al_error() {
            if ack {
                self.set_al(current, false);
                self.mem[reg::AL_STATUS_CODE..reg::AL_STATUS_CODE + 2].fill(0);
            } else {
                // An error not acknowledged: only a step down is executed.
                match AlState::from_code(requested) {
                    Some(s) if s.rank() < current.rank() => {}
                    _ => return,
                }
            }
        }
        let Some(to) = AlState::from_code(requested) else {
            self.counters.al_refusals += 1;
            self.refuse(al_code::UNKNOWN_STATE);
            return;
        };
        if to == current {
            return;
        }
        use AlState::*;
        let verdict = match (current, to) {
            (_, Init) => Ok(()),
            (_, Boot) => Err(al_code::BOOTSTRAP_NOT_SUPPORTED),
            (Init, PreOp) => self.check_mailbox(),
            (Init, _) => Err(al_code::INVALID_STATE_CHANGE),
            (PreOp, SafeOp) => self.check_process_data(),
            (PreOp, Op) => Err(al_code::INVALID_STATE_CHANGE),
            (SafeOp | Op, PreOp) | (SafeOp, Op) | (Op, SafeOp) => Ok(()),
            (Boot, _) => Err(al_code::INVALID_STATE_CHANGE),
            (s, t) if s == t => Ok(()),
            _ => Err(al_code::INVALID_STATE_CHANGE),
        };
        match verdict {
            Ok(()) => self.enter(to, AlCause::Requested),
            Err(code) => {
                self.counters.al_refusals += 1;
                self.refuse(code);
            }
        }
    }

    fn check_mailbox(&self) -> Result<(), u16> {
        let (o, i) = (self.sm(0), self.sm(1));
        let ok = o.enabled
            && o.mailbox
            && o.master_writes
            && o.start == usize::from(MBX_OUT_START)
            && o.len == usize::from(MBX_LEN)
            && i.enabled
            && i.mailbox
            && !i.master_writes
            && i.start == usize::from(MBX_IN_START)
            && i.len == usize::from(MBX_LEN);
        ok.then_some(()).ok_or(al_code::INVALID_MAILBOX_CONFIG)
    }

    /// SM2/SM3 must match the mapped PDO sizes at the contract's addresses, each covered by an
    /// FMMU of the right direction (a mapping of 0 bytes: the SM stays disabled).
    fn check_process_data(&self) -> Result<(), u16> {
        let check = |n: usize, start: u16, len: usize, master_writes: bool| -> bool {
            let sm = self.sm(n);
            if len == 0 {
                return !sm.enabled || sm.len == 0;
            }
            let sm_ok = sm.enabled
                && !sm.mailbox
                && sm.master_writes == master_writes
                && sm.start == usize::from(start)
                && sm.len == len;
            let fmmu_ok = (0..FMMU_COUNT).map(|i| self.fmmu(i)).any(|f| {
                f.enabled
                    && (if master_writes { f.write } else { f.read })
                    && f.physical <= sm.start
                    && sm.start + sm.len <= f.physical + f.len
            });
            sm_ok && fmmu_ok
        };
        if !check(2, OUTPUTS_START, self.app.output_len(), true) {
            return Err(al_code::INVALID_OUTPUT_CONFIG);
        }
        if !check(3, INPUTS_START, self.app.input_len(), false) {
            return Err(al_code::INVALID_INPUT_CONFIG);
        }
        Ok(())
    }

    fn after_datagram(&mut self) {
        let al = self.al_state();
        if self.pending_mailbox {
            self.pending_mailbox = false;
            self.counters.mailbox_requests += 1;
            let o = self.sm(0);
            let i = self.sm(1);
            let mut resp = [0u8; MBX_LEN as usize];
            let mut n = 0;
            if matches!(al, AlState::PreOp | AlState::SafeOp | AlState::Op)
                && o.start + o.len <= MEM_LEN
            {
                let req = &self.mem[o.start..o.start + o.len];
                n = self.app.mailbox(al, req, &mut resp);
            } else {
                self.counters.mailbox_dropped += 1;
            }
            self.sm_full[0] = false;
            if n > 0 {
                if !self.sm_full[1] && i.enabled && i.len >= n && i.start + i.len <= MEM_LEN {
                    self.mem[i.start..i.start + i.len].fill(0);
                    self.mem[i.start..i.start + n].copy_from_slice(&resp[..n]);
                    self.sm_full[1] = true;
                } else {
                    self.counters.mailbox_dropped += 1;
                }
            }
        }
        if self.pending_outputs {
            self.pending_outputs = false;
            self.counters.outputs_written += 1;
            let sm = self.sm(2);
            if sm.start + sm.len <= MEM_LEN {
                let data = &self.mem[sm.start..sm.start + sm.len];
                self.app.outputs(al, data, self.now_ns);
            }
            self.refresh_inputs();
        }
    }

    fn refresh_inputs(&mut self) {
        let sm = self.sm(3);
        let n = self.app.input_len();
        if sm.start == usize::from(INPUTS_START) && sm.len >= n && sm.start + n <= MEM_LEN {
            let al = self.al_state();
            self.app.inputs(al, &mut self.mem[sm.start..sm.start + n]);
        }
    }
}

fn is_sm_status(a: usize) -> bool {
    (reg::SM..reg::SM + 8 * SM_COUNT).contains(&a) && (a - reg::SM) % 8 == 5
}
