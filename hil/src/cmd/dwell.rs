//! `hil dwell`: the dwell schedule of (14)/(17) for candidates tried in a given order.

use std::process::ExitCode;

use supervisor::dwell;

#[derive(clap::Args)]
pub struct Args {
    /// M: controllers in the bank.
    #[arg(long, allow_negative_numbers = true)]
    controllers: i64,
    #[arg(long, allow_negative_numbers = true)]
    beta: f64,
    #[arg(long, allow_negative_numbers = true, default_value_t = 1.0)]
    chi: f64,
    /// Growth rates m of the candidates in the order tried, comma separated.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    rates: Vec<f64>,
    /// Detection time t_fd [s].
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.0)]
    start: f64,
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> Result<ExitCode, String> {
    cmd_dwell(a.controllers, a.beta, a.chi, &a.rates, a.start, a.json)
}

fn cmd_dwell(
    m: i64,
    beta: f64,
    chi: f64,
    rates: &[f64],
    start: f64,
    json: bool,
) -> Result<ExitCode, String> {
    if m <= 0 {
        return Err(format!(
            "--controllers must be a positive number of controllers, got {m}"
        ));
    }
    if !start.is_finite() {
        return Err(format!("--start must be a finite time, got {start}"));
    }
    let plan = dwell::plan(m as usize, beta, chi, rates, start).map_err(|e| e.to_string())?;
    if json {
        let steps: Vec<serde_json::Value> = plan
            .steps
            .iter()
            .map(|s| serde_json::json!({"step": s.step, "rate": s.rate, "budget": s.budget, "dwell_s": s.dwell, "start_s": s.start}))
            .collect();
        let v = serde_json::json!({"controllers": m, "beta": beta, "chi": chi, "steps": steps, "final_start_s": plan.final_start});
        println!("{}", serde_json::to_string_pretty(&v).expect("plain JSON"));
        return Ok(ExitCode::SUCCESS);
    }
    println!("M = {m}, beta = {beta}, chi = {chi}, detection at t = {start} s");
    println!(
        "{:>4} {:>10} {:>12} {:>10} {:>12}",
        "s", "rate m", "bound B_s", "dwell [s]", "applied at"
    );
    for s in &plan.steps {
        let b = s
            .budget
            .map_or("unbounded".to_string(), |b| format!("{b:.4}"));
        let d = s.dwell.map_or("none".to_string(), |d| format!("{d:.4}"));
        println!(
            "{:>4} {:>10.4} {:>12} {:>10} {:>12.4}",
            s.step, s.rate, b, d, s.start
        );
    }
    if plan.steps.last().is_some_and(|s| s.dwell.is_some()) {
        println!("next candidate applied for t >= {:.4} s", plan.final_start);
    }
    Ok(ExitCode::SUCCESS)
}
