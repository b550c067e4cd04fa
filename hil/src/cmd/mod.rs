//! One module per `hil` subcommand: its arguments (`Args`, parsed by clap in `main.rs`) and
//! `run`, which returns the exit code or a bad-input message (exit 2).

pub mod campaign;
pub mod compare;
pub mod design;
pub mod drive_key;
pub mod dwell;
pub mod plot;
pub mod run;
pub mod sim;
pub mod top;

/// What every summary-printing command prints (`hil sim`, `hil run`).
pub fn print_summary(s: &record::Summary) {
    println!(
        "scenario {} | {} | policy {} | {} Hz, {} ticks",
        s.scenario, s.strategy, s.policy, s.rate_hz, s.ticks
    );
    match &s.fault {
        Some(f) => println!(
            "fault: mode {} ({}) {:?} at {} s",
            f.mode, f.name, f.value, f.onset_s
        ),
        None => println!("fault: none"),
    }
    match s.detection_time_s {
        Some(t) => println!("detected at {t:.4} s ({} detection(s))", s.detections),
        None => println!("no detection"),
    }
    for w in &s.switches {
        let d = w.dwell_s.map_or("-".to_string(), |d| format!("{d:.4} s"));
        println!(
            "  {:>8.4} s  {:<4} {:<15} dwell {d}",
            w.time_s, w.controller, w.why
        );
    }
    let settle = s
        .settle_time_s
        .map_or("never".to_string(), |t| format!("{t:.3} s"));
    println!(
        "final {} (matches fault: {}), max|x| after onset {:.4?}, settled {settle}",
        s.final_controller, s.final_controller_matches_fault, s.max_abs_state
    );
}
