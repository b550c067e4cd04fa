//! The references a user compares the closed loop against, with the real loop's topology and
//! payloads but no control work: plant → supervisor (state), supervisor → bank (command),
//! plant → bank (state), bank → plant (torque), one round per tick at the same rate, placement
//! and wait strategy.
//!
//! * `iox`: the transport floor, three processes over the same iceoryx2 ports (`runtime::ports`).
//! * `udp`: three processes over UDP on loopback, the payloads as their `repr(C)` bytes.
//! * `threads`: the three roles as threads of one process over crossbeam channels (no IPC).
//!
//! Each writes the plant's round trip (state published → torque received) and the clock's
//! wake-up lateness into a histogram; the plant side counts deadline misses like the real one.

use std::net::UdpSocket;
use std::path::Path;
use std::time::Duration;

use crossbeam_channel::{bounded, Receiver, Sender, TryRecvError};
use hdrhistogram::Histogram;
use runtime::clock::{monotonic_ns, CyclicClock};
use runtime::ports::{Ports, RunId, Topic};
use runtime::samples::{Command, StateSample, TorqueSample, FLAG_LAST};
use runtime::wait::Wait;
use serde::{Deserialize, Serialize};

/// Which reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Transport {
    Iox,
    Udp,
    Threads,
}

impl Transport {
    pub fn as_str(self) -> &'static str {
        match self {
            Transport::Iox => "iox",
            Transport::Udp => "udp",
            Transport::Threads => "threads",
        }
    }
}

/// One reference cell.
#[derive(Debug, Clone, Copy)]
pub struct Cell {
    pub rate_hz: f64,
    pub ticks: u64,
    pub wait: Wait,
    /// Cores of plant, supervisor... in the order plant, bank, supervisor (as `hil run`).
    pub cores: [usize; 3],
    /// Fraction of the period the plant waits for the torque.
    pub torque_deadline: f64,
}

/// What the plant side measured.
#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct RefResult {
    pub ticks: u64,
    pub deadline_misses: u64,
    pub round_trip_ns: Vec<(f64, u64)>,
    pub lateness_ns: Vec<(f64, u64)>,
    pub round_trip_max_ns: u64,
    pub lateness_max_ns: u64,
}

pub const QUANTILES: [f64; 7] = [0.5, 0.9, 0.99, 0.999, 0.9999, 0.99999, 1.0];

fn hist() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 10_000_000_000, 3).expect("bounds")
}

fn summarize(ticks: u64, misses: u64, rt: &Histogram<u64>, late: &Histogram<u64>) -> RefResult {
    let q = |h: &Histogram<u64>| {
        QUANTILES
            .iter()
            .map(|&q| (q, h.value_at_quantile(q)))
            .collect()
    };
    RefResult {
        ticks,
        deadline_misses: misses,
        round_trip_ns: q(rt),
        lateness_ns: q(late),
        round_trip_max_ns: rt.max(),
        lateness_max_ns: late.max(),
    }
}

fn pin(core: usize) {
    if let Some(id) =
        core_affinity::get_core_ids().and_then(|ids| ids.into_iter().find(|c| c.id == core))
    {
        core_affinity::set_for_current(id);
    }
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1u64, 0u64, 0u64, 0u64) };
}

/// A role's view of the three topics, whatever the transport.
trait Link {
    fn send_state(&mut self, s: &StateSample);
    fn send_command(&mut self, c: &Command);
    fn send_torque(&mut self, t: &TorqueSample);
    fn recv_state(&mut self, wait: &Wait, deadline: u64) -> Option<StateSample>;
    fn recv_command(&mut self, wait: &Wait, deadline: u64) -> Option<Command>;
    fn recv_torque(&mut self, wait: &Wait, deadline: u64) -> Option<TorqueSample>;
}

fn plant_loop(link: &mut dyn Link, cell: &Cell) -> RefResult {
    let mut clock = CyclicClock::new(cell.rate_hz, 0).expect("rate validated");
    let period = clock.period_ns();
    let (mut rt, mut late) = (hist(), hist());
    let mut misses = 0;
    // Handshake tick, as the real plant: round 0 without a deadline (re-sent until answered,
    // so a peer that binds late does not lose it).
    let t_give_up = monotonic_ns() + 10_000_000_000;
    'handshake: while monotonic_ns() < t_give_up {
        link.send_state(&StateSample {
            seq: 0,
            t_pub_ns: monotonic_ns(),
            t_grid_ns: 0,
            ..Default::default()
        });
        let retry = monotonic_ns() + 100_000_000;
        while let Some(t) = link.recv_torque(&cell.wait, retry) {
            if t.seq == 0 {
                break 'handshake;
            }
        }
    }
    clock.start_at(monotonic_ns() + period);
    for k in 1..cell.ticks {
        let tick = clock.wait();
        late.saturating_record(tick.lateness_ns.max(1));
        let t_pub = monotonic_ns();
        link.send_state(&StateSample {
            seq: k,
            t_pub_ns: t_pub,
            t_grid_ns: 0,
            x: [0.1, 0.2, 0.3, 0.4],
            ..Default::default()
        });
        let deadline = t_pub + (cell.torque_deadline * period as f64) as u64;
        let mut got = false;
        while let Some(t) = link.recv_torque(&cell.wait, deadline) {
            if t.seq == k {
                rt.saturating_record((monotonic_ns() - t_pub).max(1));
                got = true;
                break;
            }
        }
        if !got {
            misses += 1;
        }
    }
    link.send_state(&StateSample {
        seq: cell.ticks,
        flags: FLAG_LAST,
        ..Default::default()
    });
    summarize(cell.ticks, misses, &rt, &late)
}

fn supervisor_loop(link: &mut dyn Link, wait: &Wait) {
    loop {
        let Some(s) = link.recv_state(wait, monotonic_ns() + 10_000_000_000) else {
            return;
        };
        if s.flags & FLAG_LAST != 0 {
            return;
        }
        link.send_command(&Command {
            seq: s.seq,
            t_state_ns: s.t_pub_ns,
            t_pub_ns: monotonic_ns(),
            x: [0.0; 4],
            active: 4,
            ..Default::default()
        });
    }
}

fn bank_loop(link: &mut dyn Link, wait: &Wait) {
    loop {
        let Some(mut s) = link.recv_state(wait, monotonic_ns() + 10_000_000_000) else {
            return;
        };
        // Fallen behind (a starved role): serve the newest state, as the real bank does.
        while s.flags & FLAG_LAST == 0 {
            match link.recv_state(&Wait::Spin, 0) {
                Some(newer) => s = newer,
                None => break,
            }
        }
        if s.flags & FLAG_LAST != 0 {
            return;
        }
        // A command later than this is no answer to this state (the supervisor may be gone).
        let deadline = monotonic_ns() + 100_000_000;
        while let Some(c) = link.recv_command(wait, deadline) {
            if c.seq == s.seq {
                break;
            }
        }
        link.send_torque(&TorqueSample {
            seq: s.seq,
            t_state_ns: s.t_pub_ns,
            t_pub_ns: monotonic_ns(),
            n_candidates: 5,
            ..Default::default()
        });
    }
}

// ---- iceoryx2 -------------------------------------------------------------------------

struct IoxLink {
    _ports: Ports,
    state_pub: Option<runtime::ports::Publisher<StateSample>>,
    state_sub: Option<runtime::ports::Subscriber<StateSample>>,
    cmd_pub: Option<runtime::ports::Publisher<Command>>,
    cmd_sub: Option<runtime::ports::Subscriber<Command>>,
    torque_pub: Option<runtime::ports::Publisher<TorqueSample>>,
    torque_sub: Option<runtime::ports::Subscriber<TorqueSample>>,
}

impl Link for IoxLink {
    fn send_state(&mut self, s: &StateSample) {
        let _ = self.state_pub.as_mut().expect("plant").send(s);
    }
    fn send_command(&mut self, c: &Command) {
        let _ = self.cmd_pub.as_mut().expect("supervisor").send(c);
    }
    fn send_torque(&mut self, t: &TorqueSample) {
        let _ = self.torque_pub.as_mut().expect("bank").send(t);
    }
    fn recv_state(&mut self, wait: &Wait, deadline: u64) -> Option<StateSample> {
        self.state_sub
            .as_mut()
            .expect("sub")
            .wait(wait, Some(deadline))
            .ok()
            .flatten()
    }
    fn recv_command(&mut self, wait: &Wait, deadline: u64) -> Option<Command> {
        self.cmd_sub
            .as_mut()
            .expect("bank")
            .wait(wait, Some(deadline))
            .ok()
            .flatten()
    }
    fn recv_torque(&mut self, wait: &Wait, deadline: u64) -> Option<TorqueSample> {
        self.torque_sub
            .as_mut()
            .expect("plant")
            .wait(wait, Some(deadline))
            .ok()
            .flatten()
    }
}

fn iox_link(run: &RunId, role: &str) -> Result<IoxLink, String> {
    let ports = Ports::open(run, role).map_err(|e| e.to_string())?;
    let e = |e: runtime::ports::PortError| e.to_string();
    let mut l = IoxLink {
        _ports: ports,
        state_pub: None,
        state_sub: None,
        cmd_pub: None,
        cmd_sub: None,
        torque_pub: None,
        torque_sub: None,
    };
    let p = &l._ports;
    match role {
        "plant" => {
            l.state_pub = Some(p.publisher(Topic::State).map_err(e)?);
            l.torque_sub = Some(p.subscriber(Topic::Torque).map_err(e)?);
        }
        "supervisor" => {
            l.state_sub = Some(p.subscriber(Topic::State).map_err(e)?);
            l.cmd_pub = Some(p.publisher(Topic::Command).map_err(e)?);
        }
        _ => {
            l.state_sub = Some(p.subscriber(Topic::State).map_err(e)?);
            l.cmd_sub = Some(p.subscriber(Topic::Command).map_err(e)?);
            l.torque_pub = Some(p.publisher(Topic::Torque).map_err(e)?);
        }
    }
    // Wait for the peers (the real processes do the same before their first tick).
    let t0 = monotonic_ns();
    loop {
        let ready = match role {
            "plant" => {
                l.state_pub.as_ref().unwrap().subscriber_count() >= 2
                    && l.torque_sub.as_ref().unwrap().publisher_count() >= 1
            }
            "supervisor" => {
                l.state_sub.as_ref().unwrap().publisher_count() >= 1
                    && l.cmd_pub.as_ref().unwrap().subscriber_count() >= 1
            }
            _ => {
                l.state_sub.as_ref().unwrap().publisher_count() >= 1
                    && l.cmd_sub.as_ref().unwrap().publisher_count() >= 1
                    && l.torque_pub.as_ref().unwrap().subscriber_count() >= 1
            }
        };
        if ready {
            return Ok(l);
        }
        if monotonic_ns() - t0 > 10_000_000_000 {
            return Err(format!("{role}: peers did not connect"));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

// ---- UDP ------------------------------------------------------------------------------

fn as_bytes<T: Copy>(v: &T) -> &[u8] {
    // SAFETY: the samples are plain `repr(C)` data without padding holes read as values.
    unsafe { std::slice::from_raw_parts(v as *const T as *const u8, std::mem::size_of::<T>()) }
}

fn from_bytes<T: Copy + Default>(b: &[u8]) -> Option<T> {
    if b.len() != std::mem::size_of::<T>() {
        return None;
    }
    let mut v = T::default();
    // SAFETY: sizes checked; every bit pattern of these f64/u64/u32 structs is valid.
    unsafe { std::ptr::copy_nonoverlapping(b.as_ptr(), &mut v as *mut T as *mut u8, b.len()) };
    Some(v)
}

struct UdpLink {
    sock: UdpSocket,
    /// Plant, supervisor, bank addresses.
    peers: [std::net::SocketAddr; 3],
    buf: [u8; 512],
    /// A sample of another kind read while waiting for one kind (the bank gets both).
    stash_state: Option<StateSample>,
    stash_cmd: Option<Command>,
}

impl UdpLink {
    fn recv_any(&mut self, wait: &Wait, deadline: u64) -> Option<usize> {
        let spin_until = match wait {
            Wait::Hybrid { spin_ns } => monotonic_ns() + spin_ns,
            _ => 0,
        };
        loop {
            let now = monotonic_ns();
            let blocking = matches!(wait, Wait::Event)
                || (matches!(wait, Wait::Hybrid { .. }) && now >= spin_until);
            if blocking {
                if now >= deadline {
                    return None;
                }
                let _ = self.sock.set_nonblocking(false);
                let _ = self
                    .sock
                    .set_read_timeout(Some(Duration::from_nanos((deadline - now).max(1000))));
            } else {
                let _ = self.sock.set_nonblocking(true);
            }
            match self.sock.recv(&mut self.buf) {
                Ok(n) => return Some(n),
                Err(_) if monotonic_ns() >= deadline => return None,
                Err(_) => {
                    if matches!(wait, Wait::Yield) {
                        unsafe { libc::sched_yield() };
                    }
                }
            }
        }
    }

    fn recv_kind<T: Copy + Default>(&mut self, wait: &Wait, deadline: u64) -> Option<T> {
        loop {
            let n = self.recv_any(wait, deadline)?;
            let size = std::mem::size_of::<T>();
            if n == size {
                return from_bytes(&self.buf[..n]);
            }
            if n == std::mem::size_of::<StateSample>() {
                self.stash_state = from_bytes(&self.buf[..n]);
                // The run is over: stop waiting for the other kind.
                if self
                    .stash_state
                    .is_some_and(|s: StateSample| s.flags & FLAG_LAST != 0)
                {
                    return None;
                }
            } else if n == std::mem::size_of::<Command>() {
                self.stash_cmd = from_bytes(&self.buf[..n]);
            }
        }
    }
}

impl Link for UdpLink {
    fn send_state(&mut self, s: &StateSample) {
        let _ = self.sock.send_to(as_bytes(s), self.peers[1]);
        let _ = self.sock.send_to(as_bytes(s), self.peers[2]);
    }
    fn send_command(&mut self, c: &Command) {
        let _ = self.sock.send_to(as_bytes(c), self.peers[2]);
    }
    fn send_torque(&mut self, t: &TorqueSample) {
        let _ = self.sock.send_to(as_bytes(t), self.peers[0]);
    }
    fn recv_state(&mut self, wait: &Wait, deadline: u64) -> Option<StateSample> {
        self.stash_state
            .take()
            .or_else(|| self.recv_kind(wait, deadline))
    }
    fn recv_command(&mut self, wait: &Wait, deadline: u64) -> Option<Command> {
        self.stash_cmd
            .take()
            .or_else(|| self.recv_kind(wait, deadline))
    }
    fn recv_torque(&mut self, wait: &Wait, deadline: u64) -> Option<TorqueSample> {
        self.recv_kind(wait, deadline)
    }
}

// ---- threads --------------------------------------------------------------------------

struct ChanLink {
    tx_state: Vec<Sender<StateSample>>,
    tx_cmd: Option<Sender<Command>>,
    tx_torque: Option<Sender<TorqueSample>>,
    rx_state: Option<Receiver<StateSample>>,
    rx_cmd: Option<Receiver<Command>>,
    rx_torque: Option<Receiver<TorqueSample>>,
}

fn chan_wait<T>(rx: &Receiver<T>, wait: &Wait, deadline: u64) -> Option<T> {
    let spin_until = match wait {
        Wait::Hybrid { spin_ns } => monotonic_ns() + spin_ns,
        _ => u64::MAX,
    };
    loop {
        match rx.try_recv() {
            Ok(v) => return Some(v),
            Err(TryRecvError::Disconnected) => return None,
            Err(TryRecvError::Empty) => {}
        }
        let now = monotonic_ns();
        if now >= deadline {
            return None;
        }
        match wait {
            Wait::Spin => std::hint::spin_loop(),
            Wait::Yield | Wait::Window { .. } => unsafe {
                libc::sched_yield();
            },
            Wait::Event => return rx.recv_timeout(Duration::from_nanos(deadline - now)).ok(),
            Wait::Hybrid { .. } if now >= spin_until => {
                return rx.recv_timeout(Duration::from_nanos(deadline - now)).ok()
            }
            Wait::Hybrid { .. } => std::hint::spin_loop(),
        }
    }
}

impl Link for ChanLink {
    fn send_state(&mut self, s: &StateSample) {
        for tx in &self.tx_state {
            let _ = tx.try_send(*s);
        }
    }
    fn send_command(&mut self, c: &Command) {
        let _ = self.tx_cmd.as_ref().expect("sup").try_send(*c);
    }
    fn send_torque(&mut self, t: &TorqueSample) {
        let _ = self.tx_torque.as_ref().expect("bank").try_send(*t);
    }
    fn recv_state(&mut self, wait: &Wait, deadline: u64) -> Option<StateSample> {
        chan_wait(self.rx_state.as_ref()?, wait, deadline)
    }
    fn recv_command(&mut self, wait: &Wait, deadline: u64) -> Option<Command> {
        chan_wait(self.rx_cmd.as_ref()?, wait, deadline)
    }
    fn recv_torque(&mut self, wait: &Wait, deadline: u64) -> Option<TorqueSample> {
        chan_wait(self.rx_torque.as_ref()?, wait, deadline)
    }
}

/// Runs the threads reference in this process.
pub fn run_threads(cell: &Cell) -> RefResult {
    let (ts_s, rs_s) = bounded(64);
    let (ts_b, rs_b) = bounded(64);
    let (tc, rc) = bounded(64);
    let (tt, rt) = bounded(64);
    let wait = cell.wait;
    let cores = cell.cores;
    let sup = std::thread::spawn(move || {
        pin(cores[2]);
        let mut l = ChanLink {
            tx_state: vec![],
            tx_cmd: Some(tc),
            tx_torque: None,
            rx_state: Some(rs_s),
            rx_cmd: None,
            rx_torque: None,
        };
        supervisor_loop(&mut l, &wait);
    });
    let bank = std::thread::spawn(move || {
        pin(cores[1]);
        let mut l = ChanLink {
            tx_state: vec![],
            tx_cmd: None,
            tx_torque: Some(tt),
            rx_state: Some(rs_b),
            rx_cmd: Some(rc),
            rx_torque: None,
        };
        bank_loop(&mut l, &wait);
    });
    let c = *cell;
    let plant = std::thread::spawn(move || {
        pin(c.cores[0]);
        let mut l = ChanLink {
            tx_state: vec![ts_s, ts_b],
            tx_cmd: None,
            tx_torque: None,
            rx_state: None,
            rx_cmd: None,
            rx_torque: Some(rt),
        };
        plant_loop(&mut l, &c)
    });
    let r = plant.join().expect("plant thread");
    let _ = sup.join();
    let _ = bank.join();
    r
}

/// Arguments of a reference role process (`bench ref-role ...`).
pub struct RoleArgs {
    pub transport: Transport,
    pub role: String,
    pub run_id: String,
    pub ports: [u16; 3],
    pub cell: Cell,
    pub out: std::path::PathBuf,
}

/// The body of a reference role process.
pub fn role_main(a: &RoleArgs) -> Result<(), String> {
    let core = match a.role.as_str() {
        "plant" => a.cell.cores[0],
        "bank" => a.cell.cores[1],
        _ => a.cell.cores[2],
    };
    pin(core);
    let mut link: Box<dyn Link> = match a.transport {
        Transport::Iox => Box::new(iox_link(
            &a.run_id.parse::<RunId>().map_err(|e| e.to_string())?,
            &a.role,
        )?),
        Transport::Udp => {
            let idx = match a.role.as_str() {
                "plant" => 0,
                "supervisor" => 1,
                _ => 2,
            };
            let addr = |p: u16| std::net::SocketAddr::from(([127, 0, 0, 1], p));
            let sock = UdpSocket::bind(addr(a.ports[idx]))
                .map_err(|e| format!("udp bind {}: {e}", a.ports[idx]))?;
            Box::new(UdpLink {
                sock,
                peers: [addr(a.ports[0]), addr(a.ports[1]), addr(a.ports[2])],
                buf: [0; 512],
                stash_state: None,
                stash_cmd: None,
            })
        }
        Transport::Threads => return Err("threads run in one process".into()),
    };
    match a.role.as_str() {
        "plant" => {
            let r = plant_loop(link.as_mut(), &a.cell);
            std::fs::write(
                &a.out,
                serde_json::to_string(&r).map_err(|e| e.to_string())?,
            )
            .map_err(|e| e.to_string())?;
        }
        "supervisor" => supervisor_loop(link.as_mut(), &a.cell.wait),
        _ => bank_loop(link.as_mut(), &a.cell.wait),
    }
    Ok(())
}

/// Runs a multi-process reference by re-executing this binary in the three roles.
pub fn run_processes(
    transport: Transport,
    cell: &Cell,
    scratch: &Path,
    tag: &str,
) -> Result<RefResult, String> {
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let run_id = format!("bref-{}-{}", std::process::id(), tag);
    // Fresh ports per cell: a straggler of the previous cell can never answer this one.
    let cell_no: u16 = tag
        .trim_start_matches(|c: char| !c.is_ascii_digit())
        .parse()
        .unwrap_or(0);
    let base = 20000 + (std::process::id() % 10000) as u16 + 3 * (cell_no % 3000);
    let ports = [base, base + 1, base + 2];
    let out = scratch.join(format!("{run_id}.json"));
    let mut children = Vec::new();
    for role in ["bank", "supervisor", "plant"] {
        let mut c = std::process::Command::new(&exe);
        c.arg("ref-role")
            .arg(transport.as_str())
            .arg(role)
            .arg(&run_id)
            .arg(format!("{},{},{}", ports[0], ports[1], ports[2]))
            .arg(cell.rate_hz.to_string())
            .arg(cell.ticks.to_string())
            .arg(cell.wait.to_string())
            .arg(format!(
                "{},{},{}",
                cell.cores[0], cell.cores[1], cell.cores[2]
            ))
            .arg(cell.torque_deadline.to_string())
            .arg(&out);
        children.push(c.spawn().map_err(|e| e.to_string())?);
    }
    // A reference must end: three spinning processes on one core can starve a role past the
    // plant's last sample, so every role is killed 20 s after the cell's nominal end.
    let give_up = std::time::Instant::now()
        + Duration::from_secs_f64(cell.ticks as f64 / cell.rate_hz + 20.0);
    let mut ok = true;
    for mut c in children {
        let status = loop {
            match c.try_wait() {
                Ok(Some(s)) => break Some(s),
                Ok(None) if std::time::Instant::now() < give_up => {
                    std::thread::sleep(Duration::from_millis(20))
                }
                _ => {
                    let _ = c.kill();
                    let _ = c.wait();
                    break None;
                }
            }
        };
        ok &= status.is_some_and(|s| s.success());
    }
    if transport == Transport::Iox {
        if let Ok(id) = run_id.parse::<RunId>() {
            let _ = Ports::cleanup_run(&id);
        }
    }
    // The plant's figures count; a peer killed after the plant finished does not spoil them.
    let text = std::fs::read_to_string(&out).map_err(|e| {
        format!(
            "{} reference failed (ok = {ok}): {}: {e}",
            transport.as_str(),
            out.display()
        )
    })?;
    let _ = std::fs::remove_file(&out);
    serde_json::from_str(&text).map_err(|e| e.to_string())
}

/// Parses `bench ref-role TRANSPORT ROLE RUN_ID PORTS RATE TICKS WAIT CORES DEADLINE OUT`.
pub fn parse_role(args: &[String]) -> Result<RoleArgs, String> {
    if args.len() != 10 {
        return Err(format!("ref-role needs 10 arguments, got {}", args.len()));
    }
    let transport = match args[0].as_str() {
        "iox" => Transport::Iox,
        "udp" => Transport::Udp,
        other => return Err(format!("unknown transport {other}")),
    };
    let triple = |s: &str| -> Result<[usize; 3], String> {
        let v: Vec<usize> = s
            .split(',')
            .map(|p| p.parse().map_err(|_| format!("bad list {s}")))
            .collect::<Result<_, _>>()?;
        v.try_into().map_err(|_| format!("need three values: {s}"))
    };
    let p = triple(&args[3])?;
    Ok(RoleArgs {
        transport,
        role: args[1].clone(),
        run_id: args[2].clone(),
        ports: [p[0] as u16, p[1] as u16, p[2] as u16],
        cell: Cell {
            rate_hz: args[4].parse().map_err(|_| "rate")?,
            ticks: args[5].parse().map_err(|_| "ticks")?,
            wait: args[6]
                .parse()
                .map_err(|e: runtime::wait::ParseWaitError| e.to_string())?,
            cores: triple(&args[7])?,
            torque_deadline: args[8].parse().map_err(|_| "deadline")?,
        },
        out: args[9].clone().into(),
    })
}
