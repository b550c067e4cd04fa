//! `bench loop`: the real closed loop (three processes over iceoryx2, a scenario whose fault
//! exercises the switching path) over a matrix of core placements x wait strategies x rates,
//! with the references of `refloop` measured in the same run on the same placement and wait.

use std::path::{Path, PathBuf};
use std::time::Instant;

use hil::launch::RunRequest;
use runtime::wait::Wait;
use serde::Serialize;
use serde_json::Value;

use crate::machine;
use crate::refloop::{self, Cell, RefResult, Transport};

/// What to measure.
#[derive(Debug, Clone)]
pub struct Spec {
    pub scenario: PathBuf,
    pub rates: Vec<f64>,
    /// Cores of plant, bank, supervisor.
    pub placements: Vec<[usize; 3]>,
    pub waits: Vec<Wait>,
    pub duration_s: f64,
    pub references: bool,
    pub out: PathBuf,
}

impl Spec {
    /// The full matrix: placements on 2 cores, every wait, 1/5/10 kHz.
    pub fn full(scenario: PathBuf, out: PathBuf) -> Spec {
        Spec {
            scenario,
            rates: vec![1000.0, 5000.0, 10000.0],
            placements: vec![[0, 0, 0], [0, 1, 1], [0, 0, 1], [0, 1, 0]],
            waits: vec![
                Wait::Spin,
                Wait::Yield,
                Wait::Event,
                Wait::Hybrid {
                    spin_ns: Wait::DEFAULT_HYBRID_SPIN_NS,
                },
            ],
            duration_s: 3.0,
            references: true,
            out,
        }
    }

    /// A few seconds: one placement per kind, two waits, one rate.
    pub fn quick(scenario: PathBuf, out: PathBuf) -> Spec {
        Spec {
            scenario,
            rates: vec![1000.0],
            placements: vec![[0, 0, 0], [0, 1, 1]],
            waits: vec![Wait::Yield, Wait::Event],
            duration_s: 0.6,
            references: true,
            out,
        }
    }

    /// Rejects what cannot run here, before anything starts.
    pub fn validate(&self) -> Result<(), String> {
        let n = runtime::rt::core_count();
        for p in &self.placements {
            if let Some(c) = p.iter().find(|&&c| c >= n) {
                return Err(format!(
                    "placement {p:?}: core {c} does not exist (this machine has cores 0..{})",
                    n - 1
                ));
            }
        }
        for r in &self.rates {
            if !(r.is_finite() && (100.0..=20_000.0).contains(r)) {
                return Err(format!("rate {r} Hz is outside 100..=20000 Hz"));
            }
        }
        if !(self.duration_s.is_finite() && self.duration_s > 0.0) {
            return Err(format!(
                "duration must be positive, got {}",
                self.duration_s
            ));
        }
        if self.rates.is_empty() || self.placements.is_empty() || self.waits.is_empty() {
            return Err("empty matrix".into());
        }
        Ok(())
    }
}

/// Percentiles in us, the way the report prints them.
#[derive(Debug, Clone, Serialize, Default)]
pub struct Pct {
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub p999: f64,
    pub p9999: f64,
    pub max: f64,
    pub count: u64,
}

fn pct_of(v: &Value) -> Pct {
    let f = |k: &str| v.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN);
    Pct {
        p50: f("p50_us"),
        p90: f("p90_us"),
        p99: f("p99_us"),
        p999: f("p999_us"),
        p9999: f("p9999_us"),
        max: f("max_us"),
        count: v.get("count").and_then(Value::as_u64).unwrap_or(0),
    }
}

fn pct_ref(r: &RefResult, lateness: bool) -> Pct {
    let qs = if lateness {
        &r.lateness_ns
    } else {
        &r.round_trip_ns
    };
    let at = |q: f64| {
        qs.iter()
            .find(|(qq, _)| (*qq - q).abs() < 1e-12)
            .map(|(_, v)| *v as f64 / 1e3)
            .unwrap_or(f64::NAN)
    };
    Pct {
        p50: at(0.5),
        p90: at(0.9),
        p99: at(0.99),
        p999: at(0.999),
        p9999: at(0.9999),
        max: if lateness {
            r.lateness_max_ns
        } else {
            r.round_trip_max_ns
        } as f64
            / 1e3,
        count: r.ticks,
    }
}

/// One cell of the matrix.
#[derive(Debug, Clone, Serialize)]
pub struct CellResult {
    pub rate_hz: f64,
    pub cores: [usize; 3],
    pub wait: String,
    pub ticks: u64,
    pub deadline_misses: u64,
    pub miss_rate: f64,
    pub round_trip: Pct,
    pub hops: std::collections::BTreeMap<String, Pct>,
    pub supervisor_compute: Pct,
    pub bank_compute: Pct,
    pub clock_lateness: Pct,
    pub switch_latency: Pct,
    pub switches_at_plant: usize,
    /// Every switch applied at the actuator on the tick the supervisor decided it.
    pub switch_ticks_match: bool,
    pub verdict: String,
    pub rt_warnings: Vec<String>,
    pub floor: Option<Pct>,
    pub floor_misses: Option<u64>,
    pub udp: Option<Pct>,
    pub udp_misses: Option<u64>,
    pub threads: Option<Pct>,
    pub threads_misses: Option<u64>,
    /// real p50 / floor p50 and real p99 / floor p99.
    pub overhead_p50: Option<f64>,
    pub overhead_p99: Option<f64>,
    /// udp p99 / real p99 and threads p99 / real p99 (> 1: the real loop is faster).
    pub speedup_udp_p99: Option<f64>,
    pub speedup_threads_p99: Option<f64>,
    pub run_dir: PathBuf,
}

#[derive(Debug, Serialize)]
pub struct Report {
    pub machine: Value,
    /// Whether this process may use SCHED_FIFO (the runs themselves use SCHED_OTHER unless
    /// the scenario asks for a priority).
    pub fifo_permitted: bool,
    pub scenario: String,
    pub duration_s: f64,
    pub cells: Vec<CellResult>,
}

fn read_json(p: &Path) -> Value {
    std::fs::read_to_string(p)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(Value::Null)
}

/// Runs the matrix; `progress` is called before each cell with (index, total, label).
pub fn run(spec: &Spec, mut progress: impl FnMut(usize, usize, &str)) -> Result<Report, String> {
    spec.validate()?;
    std::fs::create_dir_all(&spec.out).map_err(|e| format!("{}: {e}", spec.out.display()))?;
    let scratch = spec.out.join("scratch");
    std::fs::create_dir_all(&scratch).map_err(|e| e.to_string())?;
    let total = spec.rates.len() * spec.placements.len() * spec.waits.len();
    let mut cells = Vec::new();
    let mut i = 0;
    for &rate in &spec.rates {
        for &cores in &spec.placements {
            for &wait in &spec.waits {
                let label = format!(
                    "{:.0}Hz cores {}{}{} {}",
                    rate, cores[0], cores[1], cores[2], wait
                );
                progress(i, total, &label);
                i += 1;
                let dir = spec.out.join("cells").join(format!(
                    "{:.0}hz-{}{}{}-{}",
                    rate,
                    cores[0],
                    cores[1],
                    cores[2],
                    wait.to_string().replace(':', "-")
                ));
                let _ = std::fs::remove_dir_all(&dir);
                let req = RunRequest {
                    scenario: spec.scenario.clone(),
                    mode: Some("realtime".into()),
                    rate: Some(rate),
                    out: Some(dir.clone()),
                    wait: Some(wait.to_string()),
                    duration: Some(spec.duration_s),
                    cores: Some(cores),
                    bin_dir: None,
                    progress: false,
                    run_id: None,
                    keep_going: false,
                    ..RunRequest::default()
                };
                let t0 = Instant::now();
                let outcome = hil::launch::run(&req)?;
                let _ = t0;
                let summary = read_json(&dir.join("summary.json"));
                let rtm = &summary["runtime"];
                let plant = &rtm["plant"];
                let lat = |proc_: &Value, k: &str| pct_of(&proc_["latency"][k]);
                let ticks = plant["counters"]["states_published"].as_u64().unwrap_or(0)
                    + plant["counters"]["clock_skipped"].as_u64().unwrap_or(0);
                let misses = plant["counters"]["deadline_misses"].as_u64().unwrap_or(0);
                let mut hops = std::collections::BTreeMap::new();
                hops.insert(
                    "plant_to_supervisor".into(),
                    lat(&rtm["supervisor"], "hop_plant_to_supervisor"),
                );
                hops.insert(
                    "plant_to_bank".into(),
                    lat(&rtm["controller_bank"], "hop_plant_to_bank"),
                );
                hops.insert(
                    "supervisor_to_bank".into(),
                    lat(&rtm["controller_bank"], "hop_supervisor_to_bank"),
                );
                hops.insert("bank_to_plant".into(), lat(plant, "hop_bank_to_plant"));
                let plant_switches: Vec<u64> = plant["counters"]["switch_ticks"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .filter_map(Value::as_u64)
                    .collect();
                let sup_switches: Vec<u64> = summary["switches"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .filter(|s| {
                        matches!(
                            s["why"].as_str(),
                            Some("detected" | "dwell-expired" | "last-candidate")
                        )
                    })
                    .filter_map(|s| s["tick"].as_u64())
                    .collect();
                let ref_cell = Cell {
                    rate_hz: rate,
                    ticks: (spec.duration_s * rate) as u64,
                    wait,
                    cores,
                    torque_deadline: 0.5,
                };
                let tag = format!("{i}");
                let (floor, udp, threads) = if spec.references {
                    (
                        refloop::run_processes(
                            Transport::Iox,
                            &ref_cell,
                            &scratch,
                            &format!("i{tag}"),
                        )
                        .ok(),
                        refloop::run_processes(
                            Transport::Udp,
                            &ref_cell,
                            &scratch,
                            &format!("u{tag}"),
                        )
                        .ok(),
                        Some(refloop::run_threads(&ref_cell)),
                    )
                } else {
                    (None, None, None)
                };
                let round_trip = lat(plant, "round_trip");
                // A reference that measured nothing (it failed or starved) is reported as missing.
                let measured = |r: &&RefResult| r.round_trip_max_ns > 0;
                let fp = floor.as_ref().filter(measured).map(|r| pct_ref(r, false));
                let up = udp.as_ref().filter(measured).map(|r| pct_ref(r, false));
                let tp = threads.as_ref().filter(measured).map(|r| pct_ref(r, false));
                let ratio = |a: f64, b: f64| {
                    if b > 0.0 && a.is_finite() && b.is_finite() {
                        Some(a / b)
                    } else {
                        None
                    }
                };
                cells.push(CellResult {
                    rate_hz: rate,
                    cores,
                    wait: wait.to_string(),
                    ticks,
                    deadline_misses: misses,
                    miss_rate: if ticks > 0 {
                        misses as f64 / ticks as f64
                    } else {
                        f64::NAN
                    },
                    overhead_p50: fp.as_ref().and_then(|f| ratio(round_trip.p50, f.p50)),
                    overhead_p99: fp.as_ref().and_then(|f| ratio(round_trip.p99, f.p99)),
                    speedup_udp_p99: up.as_ref().and_then(|u| ratio(u.p99, round_trip.p99)),
                    speedup_threads_p99: tp.as_ref().and_then(|t| ratio(t.p99, round_trip.p99)),
                    round_trip,
                    hops,
                    supervisor_compute: lat(&rtm["supervisor"], "supervisor_compute"),
                    bank_compute: lat(&rtm["controller_bank"], "bank_compute"),
                    clock_lateness: lat(plant, "clock_lateness"),
                    switch_latency: lat(plant, "switch_latency"),
                    switches_at_plant: plant_switches.len(),
                    switch_ticks_match: !plant_switches.is_empty()
                        && plant_switches == sup_switches,
                    verdict: rtm["verdict"]["verdict"]
                        .as_str()
                        .unwrap_or("?")
                        .to_string(),
                    rt_warnings: plant["rt_warnings"]
                        .as_array()
                        .into_iter()
                        .flatten()
                        .filter_map(|w| w.as_str().map(String::from))
                        .collect(),
                    floor: fp,
                    floor_misses: floor.as_ref().map(|r| r.deadline_misses),
                    udp: up,
                    udp_misses: udp.as_ref().map(|r| r.deadline_misses),
                    threads: tp,
                    threads_misses: threads.as_ref().map(|r| r.deadline_misses),
                    run_dir: outcome.dir.clone(),
                });
            }
        }
    }
    let _ = std::fs::remove_dir_all(&scratch);
    Ok(Report {
        machine: machine::Machine::detect(None).json(),
        fifo_permitted: fifo_permitted(),
        scenario: spec.scenario.display().to_string(),
        duration_s: spec.duration_s,
        cells,
    })
}

/// Probes SCHED_FIFO on a short-lived thread (the priority dies with it).
fn fifo_permitted() -> bool {
    std::thread::spawn(|| unsafe {
        let param = libc::sched_param { sched_priority: 1 };
        libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) == 0
    })
    .join()
    .unwrap_or(false)
}
