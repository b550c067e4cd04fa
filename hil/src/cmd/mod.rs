//! One module per `hil` subcommand: its arguments (`Args`, parsed by clap in `main.rs`) and
//! `run`, which returns the exit code or a bad-input message (exit 2).

pub mod campaign;
pub mod compare;
pub mod design;
pub mod drive_key;
pub mod dwell;
pub mod mcap_info;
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
        Some(f) => {
            // `b = 11.69, k = 20`: the values, as the scenario file writes them.
            let values: Vec<String> = f.value.iter().map(|(k, v)| format!("{k} = {v}")).collect();
            println!(
                "fault: mode {} ({}) {} at {} s",
                f.mode,
                f.name,
                values.join(", "),
                f.onset_s
            )
        }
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
    // A fault whose onset the run never reached leaves nothing "after onset" to report.
    let unreached = s.fault.as_ref().filter(|f| f.onset_s >= s.duration_s);
    let peaks: Vec<String> = match unreached {
        Some(_) => vec!["-".to_string()],
        None => s.max_abs_state.iter().map(|v| format!("{v:.4}")).collect(),
    };
    // The paper's own result ends on another mode's controller (case 1 on u2): say why the
    // final one is not the fault's own rather than print a bare `false` that reads like a
    // failure.
    let own = match &s.fault {
        Some(f) => format!("mode {}'s own controller", f.mode),
        None => "the healthy plant's own controller".to_string(),
    };
    let last = s
        .switches
        .last()
        .filter(|w| w.controller == s.final_controller);
    let why_not = if let Some(f) = unreached {
        Some(format!(
            "the fault's onset at {} s is after the run's end",
            f.onset_s
        ))
    } else if s.fault.is_some() && s.detection_time_s.is_none() {
        Some("the fault was never detected".to_string())
    } else if last.is_some_and(|w| w.why == "accepted") {
        Some("accepted at the end of its dwell, its certificate unbroken".to_string())
    } else if last.is_some_and(|w| w.dwell_s.is_some_and(|d| w.time_s + d > s.duration_s)) {
        Some("still in its dwell at the end of the run".to_string())
    } else {
        None
    };
    let whose = match (s.final_controller_matches_fault, why_not) {
        (true, _) => own,
        (false, Some(why)) => format!("not {own}: {why}"),
        (false, None) => format!("not {own}"),
    };
    println!(
        "final {} ({whose}), max|x| after onset {}, settled {settle}",
        s.final_controller,
        peaks.join(" ")
    );
    if s.rows_dropped > 0 {
        println!(
            "trajectory: {} of {} rows dropped (the writer fell behind the loop): max|x| and the \
             settle time come from the rows kept; detections, switches and the final controller \
             from the loop itself",
            s.rows_dropped, s.ticks
        );
    }
}
