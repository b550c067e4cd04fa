//! A simulation-only run: a shipped scenario through the in-process executor, the same plant,
//! bank and supervisor nodes `hil run` drives over iceoryx2, on a simulated clock (no
//! processes, no threads, no I/O but loading the files).
//!
//! `cargo run -p examples --example sim_only [SCENARIO]` (default: the paper's case 1), from
//! the workspace root.

use std::path::PathBuf;

use hil::scenario::Scenario;
use hil::sim;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("config/scenarios/paper-case1.toml"));
    let scenario: Scenario = Scenario::load(&path)?;
    // Keep every row in memory (a `TrajectorySink`); `sim::Discard` keeps none.
    let mut rows: Vec<sim::Row> = Vec::new();
    let summary = sim::run(&scenario, None, &mut rows);
    println!(
        "{}: {} ticks at {} Hz, {} rows kept",
        summary.scenario,
        summary.ticks,
        summary.rate_hz,
        rows.len()
    );
    match summary.detection_time_s {
        Some(t) => println!("detected at {t:.4} s ({} detection(s))", summary.detections),
        None => println!("no detection"),
    }
    for s in &summary.switches {
        println!("  {:.4} s  {:<4} {}", s.time_s, s.controller, s.why);
    }
    println!(
        "final {} (matches the fault: {})",
        summary.final_controller, summary.final_controller_matches_fault
    );
    Ok(())
}
