//! What one cyclic frame costs the emulated SubDevice: `Esc::process` of ethercrab's cycle
//! frame (LRW of the default 54 + 20 byte image and an FPRD of the AL status) in OP, against a
//! NOP frame of the same length, side by side in one run; percentiles in ns.
//!
//! `cargo run --release -p ethercat-emulator --example process_cost`

use std::time::Instant;

use drive_emulator::server::Axis;
use ethercat_emulator::drive::{Clock, DriveSettings};
use ethercat_emulator::frame::{self, physical, Command};
use ethercat_emulator::new_subdevice;

struct Inertia([f64; 2]);
impl Axis for Inertia {
    fn state(&self) -> [f64; 4] {
        [self.0[0], self.0[1], self.0[0], self.0[1]]
    }
    fn step(&mut self, u: f64) {
        self.0[0] += self.0[1] * 1e-3;
        self.0[1] += u * 1e-3;
    }
}

fn main() {
    let settings = DriveSettings {
        clock: Clock::Lockstep,
        torque_limit: 10.0,
        rated_torque_mnm: 10_000,
        max_tick_jump: 1000,
    };
    let mut esc = new_subdevice(Inertia([0.0; 2]), settings);
    let me = 0x1000u16;
    let main = [0x10; 6];
    let mut run = |list: &[(Command, u8, u32, &[u8], u16)]| {
        let mut f = frame::build(main, list);
        esc.process(&mut f, 0);
    };
    // Bring it to OP the way ethercrab does (station address, SMs, FMMUs, AL requests).
    run(&[(Command::Apwr, 0, physical(0, 0x10), &me.to_le_bytes(), 0)]);
    let sm = |s: u16, l: u16, c: u8| {
        let mut b = [0u8; 8];
        b[0..2].copy_from_slice(&s.to_le_bytes());
        b[2..4].copy_from_slice(&l.to_le_bytes());
        b[4] = c;
        b[6] = 1;
        b
    };
    let mut sms = Vec::new();
    for (s, l, c) in [
        (0x1000, 128, 0x26),
        (0x1080, 128, 0x22),
        (0x1100, 20, 0x64),
        (0x1180, 54, 0x20),
    ] {
        sms.extend_from_slice(&sm(s, l, c));
    }
    run(&[(Command::Fpwr, 0, physical(me, 0x800), &sms, 0)]);
    let fmmu = |log: u32, len: u16, phys: u16, ty: u8| {
        let mut f = [0u8; 16];
        f[0..4].copy_from_slice(&log.to_le_bytes());
        f[4..6].copy_from_slice(&len.to_le_bytes());
        f[7] = 7;
        f[8..10].copy_from_slice(&phys.to_le_bytes());
        f[11] = ty;
        f[12] = 1;
        f
    };
    let mut fm = fmmu(54, 20, 0x1100, 2).to_vec();
    fm.extend_from_slice(&fmmu(0, 54, 0x1180, 1));
    run(&[(Command::Fpwr, 0, physical(me, 0x600), &fm, 0)]);
    for s in [2u16, 4, 8] {
        run(&[(Command::Fpwr, 0, physical(me, 0x120), &s.to_le_bytes(), 0)]);
    }
    assert_eq!(esc.al_state(), ethercat_emulator::esc::AlState::Op);
    let cycle_data = [0u8; 74];
    let mut cyc = frame::build(
        main,
        &[
            (Command::Lrw, 1, 0, &cycle_data, 0),
            (Command::Fprd, 2, physical(me, 0x130), &[0, 0], 0),
        ],
    );
    let nop = frame::build(main, &[(Command::Nop, 1, 0, &[0u8; 88], 0)]);
    const N: usize = 200_000;
    let (mut t_cyc, mut t_nop) = (Vec::with_capacity(N), Vec::with_capacity(N));
    let mut f = nop.clone();
    for k in 0..N as u64 {
        // A new setpoint tick every cycle: one period integrated per frame.
        cyc[26 + 66..26 + 74].copy_from_slice(&k.to_le_bytes());
        let mut g = cyc.clone();
        let t = Instant::now();
        esc.process(&mut g, k);
        t_cyc.push(t.elapsed().as_nanos() as u64);
        f.copy_from_slice(&nop);
        let t = Instant::now();
        esc.process(&mut f, k);
        t_nop.push(t.elapsed().as_nanos() as u64);
    }
    let pct = |v: &mut Vec<u64>, p: f64| {
        v.sort_unstable();
        v[((v.len() as f64 - 1.0) * p) as usize]
    };
    for (name, v) in [
        ("cycle (LRW 74 B + FPRD)", &mut t_cyc),
        ("NOP 88 B", &mut t_nop),
    ] {
        println!(
            "{name}: p50 {} ns, p99 {} ns, p99.9 {} ns, max {} ns ({N} frames)",
            pct(v, 0.5),
            pct(v, 0.99),
            pct(v, 0.999),
            pct(v, 1.0)
        );
    }
}
