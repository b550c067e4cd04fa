//! Renders every figure of some run directories:
//! `cargo run -p plot --example render -- OUT_DIR RUN_DIR[=LABEL]...`
//! and a synthetic latency percentile spectrum into OUT_DIR/spectrum.{svg,png}.

use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = args
        .next()
        .ok_or("usage: render OUT_DIR RUN_DIR[=LABEL]...")?;
    let mut runs = Vec::new();
    for a in args {
        let (dir, label) = match a.split_once('=') {
            Some((d, l)) => (d.to_string(), Some(l.to_string())),
            None => (a, None),
        };
        let run = plot::Run::load(&dir)?;
        runs.push(match label {
            Some(l) => run.with_label(l),
            None => run,
        });
    }
    let mut files = plot::all(&runs, Path::new(&out))?;
    // A synthetic spectrum: log-normal-ish latencies.
    let qs: Vec<f64> = (0..=400)
        .map(|i| 1.0 - 10f64.powf(-(i as f64) / 80.0))
        .collect();
    let series: Vec<(String, Vec<(f64, f64)>)> = [("spin", 2.0), ("event", 9.0)]
        .iter()
        .map(|(n, base)| {
            let pts = qs
                .iter()
                .map(|&q| (q, base * (1.0 + (1.0 / (1.0 - q)).ln().powi(2) / 6.0)))
                .collect();
            (n.to_string(), pts)
        })
        .collect();
    files.extend(plot::percentile_spectrum(
        &series,
        "Supervisor tick latency (synthetic)",
        &Path::new(&out).join("spectrum"),
    )?);
    for f in files {
        println!("{}", f.display());
    }
    Ok(())
}
