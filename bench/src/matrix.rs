//! `bench loop`: the real closed loop (three processes over iceoryx2, a scenario whose fault
//! exercises the switching path) over a matrix of loads x core placements x scheduling variants
//! x rates, with the references of `refloop` measured in the same run on the same placement,
//! scheduling and wait; then the scheduling matrix of the bare loop (`sched`).
//!
//! A variant at SCHED_FIFO needs `hil run --sched fifo --priority N`; when the `hil` binary does
//! not accept `--sched` yet, its real-loop cell is skipped (listed in `real_skipped`) and only
//! the references run.

use std::path::{Path, PathBuf};
use std::time::Instant;

use hil::launch::RunRequest;
use runtime::wait::Wait;
use serde::Serialize;
use serde_json::Value;

use crate::load::Load;
use crate::machine;
use crate::refloop::{self, Cell, Hops, RefResult, Transport};
use crate::sched::{self, SchedCell, SchedSpec, Variant};

/// What to measure.
#[derive(Debug, Clone)]
pub struct Spec {
    pub scenario: PathBuf,
    pub rates: Vec<f64>,
    /// Cores of plant, bank, supervisor.
    pub placements: Vec<[usize; 3]>,
    /// Waits of the real-loop matrix at SCHED_OTHER (used when `variants` is `None`).
    pub waits: Vec<Wait>,
    /// Scheduling variants of the real loop (default: `waits` at SCHED_OTHER).
    pub variants: Option<Vec<Variant>>,
    pub loads: Vec<Load>,
    pub duration_s: f64,
    pub references: bool,
    /// Run the real `hil run` cells (`--no-real`: only the references and the bare matrix).
    pub real: bool,
    /// The bare-loop scheduling matrix (`None`: not run).
    pub bare: Option<BareSpec>,
    /// SCHED_FIFO priority of every FIFO variant.
    pub priority: i32,
    /// Keep the cell's CPUs awake (`runtime::awake`) in the real cells (`hil run
    /// --keep-awake`) and around their references alike.
    pub keep_awake: bool,
    /// Hold a CPU latency request of 0 us for the whole run (`runtime::awake::PollingIdle`),
    /// every cell and reference alike; false passes `--no-pm-qos` to the real cells.
    pub pm_qos: bool,
    /// Each real cell and its references this many times in a row (>= 1): one 20 s cell does
    /// not settle a p99 ratio on a host whose noise moves it 1.05-1.76x minutes apart
    /// (2026-12-24); the report gives each round and the median ratios.
    pub rounds: usize,
    pub out: PathBuf,
}

/// The dimensions of the bare-loop scheduling matrix that are its own (loads, rates and
/// placements are the run's).
#[derive(Debug, Clone)]
pub struct BareSpec {
    pub variants: Vec<Variant>,
    pub hops: Vec<Hops>,
    /// Seconds per cell (default: the run's duration).
    pub duration_s: Option<f64>,
    /// Placements (default: the run's).
    pub placements: Option<Vec<[usize; 3]>>,
}

/// The SCHED_FIFO priority of the FIFO variants unless `--priority` says otherwise.
pub const DEFAULT_PRIORITY: i32 = 80;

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
            variants: None,
            loads: vec![Load::Quiet],
            duration_s: 3.0,
            references: true,
            real: true,
            bare: None,
            priority: DEFAULT_PRIORITY,
            keep_awake: false,
            pm_qos: true,
            rounds: 1,
            out,
        }
    }

    /// A few seconds: one placement per kind, two waits, one rate; a four-cell bare matrix
    /// (quiet, OTHER + yield and FIFO + window, three and two hops).
    pub fn quick(scenario: PathBuf, out: PathBuf) -> Spec {
        Spec {
            scenario,
            rates: vec![1000.0],
            placements: vec![[0, 0, 0], [0, 1, 1]],
            waits: vec![Wait::Yield, Wait::Event],
            variants: None,
            loads: vec![Load::Quiet],
            duration_s: 0.6,
            references: true,
            real: true,
            bare: Some(BareSpec {
                variants: vec![
                    Variant::parse("other+yield").expect("valid"),
                    Variant::parse("fifo+window").expect("valid"),
                ],
                hops: vec![Hops::Three, Hops::Two],
                duration_s: Some(0.3),
                placements: Some(vec![[0, 0, 0]]),
            }),
            priority: DEFAULT_PRIORITY,
            keep_awake: false,
            pm_qos: true,
            rounds: 1,
            out,
        }
    }

    /// The real loop's variants.
    pub fn real_variants(&self) -> Vec<Variant> {
        self.variants.clone().unwrap_or_else(|| {
            self.waits
                .iter()
                .map(|&wait| Variant { fifo: false, wait })
                .collect()
        })
    }

    /// Rejects what cannot run here, before anything starts.
    pub fn validate(&self) -> Result<(), String> {
        if self.rounds == 0 {
            return Err("--rounds must be at least 1".into());
        }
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
        if self.rates.is_empty()
            || self.placements.is_empty()
            || self.real_variants().is_empty()
            || self.loads.is_empty()
        {
            return Err("empty matrix".into());
        }
        if let Some(b) = &self.bare {
            if b.variants.is_empty() || b.hops.is_empty() {
                return Err("empty bare-loop matrix".into());
            }
            if let Some(d) = b.duration_s {
                if !(d.is_finite() && d > 0.0) {
                    return Err(format!("bare-loop duration must be positive, got {d}"));
                }
            }
        }
        if !(1..=99).contains(&self.priority) {
            return Err(format!("priority {} is outside 1..=99", self.priority));
        }
        if !self.real && self.bare.is_none() && !self.references {
            return Err("nothing to measure (--no-real without the bare matrix)".into());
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

pub(crate) fn pct_ref(r: &RefResult, lateness: bool) -> Pct {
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
        // Round trips: the ticks answered in time (older results without `served`: all).
        count: if lateness || r.served == 0 {
            r.ticks
        } else {
            r.served
        },
    }
}

/// One cell of the matrix.
#[derive(Debug, Clone, Serialize)]
pub struct CellResult {
    /// Which of the spec's rounds (1-based).
    pub round: usize,
    /// The real cell's spinners all ran (`runtime.host.keep_awake` of its summary) and so did
    /// its references' (false when keep-awake was not asked for).
    pub kept_awake: bool,
    pub load: String,
    pub rate_hz: f64,
    pub cores: [usize; 3],
    /// `other` or `fifo`.
    pub sched: String,
    pub wait: String,
    pub ticks: u64,
    pub deadline_misses: u64,
    /// Grid points the plant's clock skipped (`clock_skipped`).
    pub clock_skipped: u64,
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
    pub floor_skipped: Option<u64>,
    pub udp: Option<Pct>,
    pub udp_misses: Option<u64>,
    pub threads: Option<Pct>,
    pub threads_misses: Option<u64>,
    /// The phase the iceoryx2 floor's grid ran at, µs past multiples of the period: the real
    /// cell's (`runtime.grid_phase` of its summary).
    pub floor_grid_phase_us: Option<f64>,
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
    /// The machine's facts (preemption model, RT throttling, SCHED_FIFO permission).
    pub host: runtime::host::HostFacts,
    pub scenario: String,
    pub duration_s: f64,
    /// The real cells and their references ran with the cell's CPUs kept awake.
    pub keep_awake: bool,
    /// The run's CPU latency request and what each CPU's idle loop did.
    pub cpu_latency: runtime::awake::CpuLatencyReport,
    pub cells: Vec<CellResult>,
    /// Real-loop cells not run, and why.
    pub real_skipped: Vec<String>,
    /// The bare-loop scheduling matrix.
    pub sched_cells: Vec<SchedCell>,
}

/// The phase the real cell's plant ran its grid at, ns past multiples of the period (its
/// `grid_t0_ns`), or `hil run`'s default when the summary lacks it.
fn ran_at_phase_ns(plant: &Value, rate_hz: f64) -> u64 {
    plant["counters"]["grid_t0_ns"]
        .as_u64()
        .filter(|&t0| t0 > 0)
        .map(|t0| t0 % (1e9 / rate_hz).round() as u64)
        .unwrap_or_else(|| crate::sched::grid_phase_ns(rate_hz))
}

/// Whether the `hil` binary next to this one accepts `hil run --sched` (the lead's flags of
/// issue 10).
pub fn hil_accepts_sched() -> bool {
    let Some(hil) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(|d| d.join("hil")))
    else {
        return false;
    };
    std::process::Command::new(hil)
        .args(["run", "--help"])
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).contains("--sched"))
        .unwrap_or(false)
}

/// A real-loop cell through the `hil` binary, for the flags the library request does not have
/// (`--sched fifo --priority N`).
fn run_hil_cli(
    spec: &Spec,
    rate: f64,
    cores: [usize; 3],
    v: &Variant,
    dir: &Path,
    pm_qos: bool,
) -> Result<PathBuf, String> {
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let hil = exe.parent().ok_or("no binary directory")?.join("hil");
    let mut c = std::process::Command::new(hil);
    c.arg("run")
        .arg(&spec.scenario)
        .args(["--mode", "realtime"])
        .arg("--rate")
        .arg(rate.to_string())
        .arg("--out")
        .arg(dir)
        .arg("--wait")
        .arg(v.wait.to_string())
        .arg("--duration")
        .arg(spec.duration_s.to_string())
        .arg("--cores")
        .arg(format!("{},{},{}", cores[0], cores[1], cores[2]));
    if spec.keep_awake {
        c.arg("--keep-awake");
    }
    if !pm_qos {
        c.arg("--no-pm-qos");
    }
    if v.fifo {
        c.args(["--sched", "fifo", "--priority"])
            .arg(spec.priority.to_string());
    } else {
        c.args(["--sched", "other"]);
    }
    let o = c.output().map_err(|e| e.to_string())?;
    // A FAIL verdict (exit 3) still wrote the run directory.
    if !dir.join("summary.json").is_file() {
        return Err(format!(
            "hil run failed ({}): {}",
            o.status,
            String::from_utf8_lossy(&o.stderr)
        ));
    }
    Ok(dir.to_path_buf())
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
    // One request for the whole run: the references and the bare matrix get what the real
    // cells' launcher holds for them.
    let polling = runtime::awake::PollingIdle::start(spec.pm_qos);
    if let Some(w) = polling.warning() {
        eprintln!("bench loop: warning: {w}; the cells run without one");
    }
    if let Some(n) = polling.note() {
        eprintln!("bench loop: note: {n}");
    }
    // The real cells' launchers hold theirs too (a second request, harmless), unless the
    // bench's was refused: then they are told not to ask, rather than warn once a cell.
    let cell_pm_qos = spec.pm_qos && polling.held();
    std::fs::create_dir_all(&spec.out).map_err(|e| format!("{}: {e}", spec.out.display()))?;
    let scratch = spec.out.join("scratch");
    std::fs::create_dir_all(&scratch).map_err(|e| e.to_string())?;
    let variants = spec.real_variants();
    let real_cells = if spec.real {
        spec.loads.len() * spec.rates.len() * spec.placements.len() * variants.len() * spec.rounds
    } else {
        0
    };
    let bare_spec = spec.bare.as_ref().map(|b| SchedSpec {
        loads: spec.loads.clone(),
        rates: spec.rates.clone(),
        placements: b
            .placements
            .clone()
            .unwrap_or_else(|| spec.placements.clone()),
        variants: b.variants.clone(),
        hops: b.hops.clone(),
        duration_s: b.duration_s.unwrap_or(spec.duration_s),
        priority: spec.priority,
    });
    let total = real_cells + bare_spec.as_ref().map_or(0, SchedSpec::cells);
    let sched_ok = variants.iter().any(|v| v.fifo) && spec.real && hil_accepts_sched();
    let mut cells = Vec::new();
    let mut real_skipped = Vec::new();
    let mut i = 0;
    for load in spec.loads.iter().filter(|_| spec.real) {
        let mut hogs = load.start()?;
        for &rate in &spec.rates {
            for &cores in &spec.placements {
                for (v, round) in variants
                    .iter()
                    .flat_map(|v| (1..=spec.rounds).map(move |r| (v, r)))
                {
                    let wait = v.wait.clamped_to_period((1e9 / rate).round() as u64);
                    let v = Variant { wait, ..*v };
                    let of_rounds = if spec.rounds > 1 {
                        format!(" round {round}/{}", spec.rounds)
                    } else {
                        String::new()
                    };
                    let label = format!(
                        "{} {:.0}Hz cores {}{}{} {}{of_rounds}",
                        load.name(),
                        rate,
                        cores[0],
                        cores[1],
                        cores[2],
                        v.name()
                    );
                    progress(i, total, &label);
                    i += 1;
                    let dir = spec.out.join("cells").join(format!(
                        "{}-{:.0}hz-{}{}{}-{}{}",
                        load.name().replace(':', "-"),
                        rate,
                        cores[0],
                        cores[1],
                        cores[2],
                        v.name().replace([':', '+'], "-"),
                        if spec.rounds > 1 {
                            format!("-r{round}")
                        } else {
                            String::new()
                        }
                    ));
                    let _ = std::fs::remove_dir_all(&dir);
                    let run_dir = if v.fifo {
                        if !sched_ok {
                            real_skipped
                                .push(format!("{label}: `hil run` does not accept --sched yet"));
                            continue;
                        }
                        run_hil_cli(spec, rate, cores, &v, &dir, cell_pm_qos)?
                    } else {
                        let req = RunRequest {
                            scenario: spec.scenario.clone(),
                            mode: Some("realtime".into()),
                            rate: Some(rate),
                            out: Some(dir.clone()),
                            wait: Some(wait.to_string()),
                            duration: Some(spec.duration_s),
                            cores: Some(cores),
                            keep_awake: Some(spec.keep_awake),
                            pm_qos: Some(cell_pm_qos),
                            ..Default::default()
                        };
                        let t0 = Instant::now();
                        let outcome = hil::launch::run(&req)?;
                        let _ = t0;
                        outcome.dir
                    };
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
                        sched: v.sched(spec.priority),
                        hops: Hops::Three,
                        // The kernel's tick falls alike for both.
                        grid_phase_ns: ran_at_phase_ns(plant, rate),
                    };
                    let tag = format!("{i}");
                    // The references get what the real cell got: its CPUs kept awake or not.
                    let awake = (spec.references && spec.keep_awake)
                        .then(|| {
                            runtime::awake::KeepAwake::start(&cores)
                                .map_err(|e| eprintln!("bench loop: warning: keep-awake: {e}"))
                                .ok()
                        })
                        .flatten();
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
                    let refs_awake = awake.map(|a| a.stop().all_spinning()).unwrap_or(false);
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
                        round,
                        load: load.name(),
                        rate_hz: rate,
                        cores,
                        sched: if v.fifo { "fifo" } else { "other" }.into(),
                        wait: wait.to_string(),
                        ticks,
                        deadline_misses: misses,
                        clock_skipped: plant["counters"]["clock_skipped"].as_u64().unwrap_or(0),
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
                        floor_skipped: floor.as_ref().map(|r| r.skipped),
                        udp: up,
                        udp_misses: udp.as_ref().map(|r| r.deadline_misses),
                        threads: tp,
                        threads_misses: threads.as_ref().map(|r| r.deadline_misses),
                        floor_grid_phase_us: floor.as_ref().and_then(|r| r.grid_phase_us(rate)),
                        kept_awake: refs_awake
                            && serde_json::from_value::<runtime::awake::AwakeReport>(
                                rtm["host"]["keep_awake"].clone(),
                            )
                            .is_ok_and(|r| !r.spinners.is_empty() && r.all_spinning()),
                        run_dir: run_dir.clone(),
                    });
                    if !hogs.all_running() {
                        return Err(format!("a hog of load {} died", load.name()));
                    }
                }
            }
        }
        drop(hogs);
    }
    let sched_cells = match &bare_spec {
        Some(b) => sched::run(b, &scratch, |j, _, label| {
            progress(real_cells + j, total, label)
        })?,
        None => Vec::new(),
    };
    let _ = std::fs::remove_dir_all(&scratch);
    Ok(Report {
        machine: machine::Machine::detect(None).json(),
        fifo_permitted: fifo_permitted(),
        host: runtime::host::HostFacts::read(),
        scenario: spec.scenario.display().to_string(),
        duration_s: spec.duration_s,
        keep_awake: spec.keep_awake,
        cpu_latency: polling.finish(),
        cells,
        real_skipped,
        sched_cells,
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The references take the phase the real plant ran at, not the configured one.
    #[test]
    fn references_run_at_the_phase_the_real_plant_ran_at() {
        let plant = serde_json::json!({"counters": {"grid_t0_ns": 7_000_500_000u64}});
        assert_eq!(ran_at_phase_ns(&plant, 1000.0), 500_000);
        assert_eq!(ran_at_phase_ns(&plant, 2000.0), 0);
        // No grid recorded: `hil run`'s default at the rate.
        let none = serde_json::json!({"counters": {}});
        assert_eq!(ran_at_phase_ns(&none, 1000.0), 750_000);
        assert_eq!(ran_at_phase_ns(&none, 2000.0), 375_000);
        assert_eq!(ran_at_phase_ns(&none, 10_000.0), 0);
    }
}
