//! trajectory.csv stays small: floats in shortest round-trip form (exponents for tiny values),
//! times as the tick index reads, bounded rows, and long runs decimated by default so that
//! 3 minutes at 10 kHz stay under 60 MB. Bytes and counts only.

mod common;

use common::{hil, ok, read, replace_once, TempDir};

fn scenario(tmp: &TempDir, rate: &str, duration: &str, extra: &str) -> std::path::PathBuf {
    let text = common::shipped_scenario_text("scenarios/paper-case1.toml");
    let text = replace_once(&text, "rate_hz = 1000.0", &format!("rate_hz = {rate}"));
    let text = replace_once(
        &text,
        "duration_s = 6.0",
        &format!("duration_s = {duration}\n{extra}"),
    );
    let p = tmp.join("scenario.toml");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn three_minutes_at_10_khz_stay_under_60_mb() {
    let tmp = TempDir::new("records-10k");
    let scn = scenario(&tmp, "10000.0", "180.0", "");
    let out = tmp.join("sim");
    ok(&hil([
        "sim",
        scn.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        // This test is about trajectory.csv; run.mcap of 1.8 M ticks is ~0.5 GB.
        "--no-mcap",
    ]));
    let csv = out.join("trajectory.csv");
    let bytes = std::fs::metadata(&csv).unwrap().len();
    let text = read(&csv);
    let rows = text.lines().count() as u64 - 1;
    eprintln!(
        "3 min at 10 kHz: {bytes} bytes, {rows} rows, {:.1} bytes per row",
        bytes as f64 / rows as f64
    );
    assert!(bytes < 60_000_000, "{bytes} bytes");
    // Every 10th of 1 800 000 ticks (hil::scenario::RECORD_ROWS = 190 000).
    assert_eq!(rows, 180_000);
    let max = record::trajectory::max_line_len(5);
    let mut saw_exponent = false;
    for (i, line) in text.lines().skip(1).enumerate() {
        assert!(line.len() <= max, "row {i}: {} bytes: {line}", line.len());
        let mut fields = line.split(',');
        let t = fields.next().unwrap();
        // The tick's time as written by hand: tick 10 i at 10 kHz.
        let want = i as f64 * 10.0 / 10_000.0;
        assert_eq!(t.parse::<f64>().unwrap(), want, "row {i}: {t}");
        assert!(t.len() <= 9, "row {i}: time {t}");
        saw_exponent |= line.contains("e-");
        for f in fields {
            assert!(f.parse::<f64>().is_ok(), "row {i}: field {f}");
        }
    }
    assert!(saw_exponent, "the decaying state is written with exponents");
}

#[test]
fn record_every_is_a_scenario_key_and_is_checked() {
    let tmp = TempDir::new("records-every");
    let scn = scenario(&tmp, "1000.0", "2.0", "record_every = 7\n");
    let t = read(&scn);
    let t = replace_once(&t, "onset_s = 1.5", "onset_s = 1.0");
    std::fs::write(&scn, t).unwrap();
    let out = tmp.join("sim");
    ok(&hil([
        "sim",
        scn.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]));
    let text = read(&out.join("trajectory.csv"));
    // Ticks 0, 7, ..., 1995.
    assert_eq!(text.lines().count() - 1, 2000usize.div_ceil(7));
    assert!(text.lines().nth(2).unwrap().starts_with("0.007,"));
    let bad = read(&scn).replace("record_every = 7", "record_every = 0");
    std::fs::write(&scn, bad).unwrap();
    let o = hil([
        "sim",
        scn.to_str().unwrap(),
        "--out",
        tmp.join("x").to_str().unwrap(),
    ]);
    let err = common::bad_input(&o);
    assert!(err.contains("key `record_every`"), "{err}");
}

#[test]
fn a_decimated_lockstep_run_records_what_hil_sim_records() {
    let tmp = TempDir::new("records-run");
    let scn = scenario(&tmp, "1000.0", "2.0", "record_every = 7\n");
    let t = read(&scn);
    std::fs::write(&scn, replace_once(&t, "onset_s = 1.5", "onset_s = 1.0")).unwrap();
    let (d_run, d_sim) = (tmp.join("run"), tmp.join("sim"));
    let id = format!("t-records-{}", std::process::id());
    ok(&hil([
        "run",
        scn.to_str().unwrap(),
        "--mode",
        "lockstep",
        "--out",
        d_run.to_str().unwrap(),
        "--run-id",
        &id,
    ]));
    ok(&hil([
        "sim",
        scn.to_str().unwrap(),
        "--out",
        d_sim.to_str().unwrap(),
    ]));
    let (a, b) = (
        read(&d_run.join("trajectory.csv")),
        read(&d_sim.join("trajectory.csv")),
    );
    assert_eq!(a.lines().count(), 2000usize.div_ceil(7) + 1);
    assert!(a == b, "hil run and hil sim record different rows");
    let run: runtime::ports::RunId = id.parse().unwrap();
    assert!(
        runtime::ports::Ports::run_files(&run).is_empty(),
        "run files left behind"
    );
}
