//! A run record (`trajectory.csv` + `summary.json`, written by `hil sim` / `hil run`) read back
//! for plotting.

use std::path::{Path, PathBuf};

use crate::PlotError;

/// One run, as the figures need it.
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    /// Legend label ("Algorithm 1", "standard FI", ...). [`Run::load`] derives it from the
    /// summary; override it with [`Run::with_label`].
    pub label: String,
    /// The run directory it was loaded from.
    pub dir: PathBuf,
    /// Scenario name from the summary ("" if absent).
    pub scenario: String,
    /// Algorithm number from the summary, if present.
    pub algorithm: Option<u8>,
    /// Sample times [s].
    pub t: Vec<f64>,
    /// State per sample: theta_m, omega_m, theta_l, omega_l.
    pub x: Vec<[f64; 4]>,
    /// Active controller per sample, 1-based.
    pub active: Vec<u32>,
    /// V_i per controller i (outer index: controller, 0-based; inner: sample).
    pub v: Vec<Vec<f64>>,
    /// Detector threshold per sample (may be inf at detector resets).
    pub threshold: Vec<f64>,
    /// Applied torque per sample.
    pub torque: Vec<f64>,
    /// First detection [s], if any.
    pub detection_time_s: Option<f64>,
    /// Fault onset [s], if a fault was injected.
    pub onset_s: Option<f64>,
    /// Supervisor decisions: (time [s], controller, why).
    pub switches: Vec<(f64, String, String)>,
}

impl Run {
    /// Reads `dir/trajectory.csv` and `dir/summary.json`.
    pub fn load(dir: impl AsRef<Path>) -> Result<Run, PlotError> {
        let dir = dir.as_ref();
        let csv_path = dir.join("trajectory.csv");
        let json_path = dir.join("summary.json");
        let csv = read(&csv_path)?;
        let json = read(&json_path)?;
        let mut run = parse_csv(&csv, &csv_path)?;
        parse_summary(&json, &json_path, &mut run)?;
        run.dir = dir.to_path_buf();
        if run.label.is_empty() {
            run.label = dir
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| dir.display().to_string());
        }
        Ok(run)
    }

    /// The same run with another legend label.
    pub fn with_label(mut self, label: impl Into<String>) -> Run {
        self.label = label.into();
        self
    }

    /// Number of controllers M (columns V1..VM).
    pub fn controllers(&self) -> usize {
        self.v.len()
    }

    /// V of the active controller at sample k: `v[active[k]-1][k]` (NaN if out of range).
    pub fn v_active(&self, k: usize) -> f64 {
        let a = self.active[k] as usize;
        if a == 0 || a > self.v.len() {
            return f64::NAN;
        }
        self.v[a - 1][k]
    }
}

fn read(path: &Path) -> Result<String, PlotError> {
    std::fs::read_to_string(path).map_err(|source| PlotError::Io {
        path: path.to_path_buf(),
        source,
    })
}

fn parse_err(path: &Path, line: usize, msg: impl Into<String>) -> PlotError {
    PlotError::Parse {
        path: path.to_path_buf(),
        line: Some(line),
        msg: msg.into(),
    }
}

fn parse_csv(text: &str, path: &Path) -> Result<Run, PlotError> {
    let mut lines = text.lines().enumerate();
    let header = match lines.next() {
        Some((_, h)) => h,
        None => return Err(parse_err(path, 1, "empty file, expected a header")),
    };
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let find = |name: &str| -> Result<usize, PlotError> {
        cols.iter()
            .position(|c| *c == name)
            .ok_or_else(|| parse_err(path, 1, format!("missing column `{name}`")))
    };
    let c_t = find("time_s")?;
    let c_x = [
        find("theta_m")?,
        find("omega_m")?,
        find("theta_l")?,
        find("omega_l")?,
    ];
    let c_active = find("active")?;
    let c_thr = find("threshold")?;
    let c_tq = find("torque")?;
    let mut c_v = Vec::new();
    for i in 1.. {
        match cols.iter().position(|c| *c == format!("V{i}")) {
            Some(c) => c_v.push(c),
            None => break,
        }
    }
    if c_v.is_empty() {
        return Err(parse_err(path, 1, "no V1..VM columns"));
    }

    let mut run = Run {
        label: String::new(),
        dir: PathBuf::new(),
        scenario: String::new(),
        algorithm: None,
        t: Vec::new(),
        x: Vec::new(),
        active: Vec::new(),
        v: vec![Vec::new(); c_v.len()],
        threshold: Vec::new(),
        torque: Vec::new(),
        detection_time_s: None,
        onset_s: None,
        switches: Vec::new(),
    };
    let mut fields: Vec<&str> = Vec::with_capacity(cols.len());
    for (i, line) in lines {
        let lineno = i + 1;
        if line.trim().is_empty() {
            continue;
        }
        fields.clear();
        fields.extend(line.split(',').map(str::trim));
        if fields.len() != cols.len() {
            return Err(parse_err(
                path,
                lineno,
                format!("{} fields, the header has {}", fields.len(), cols.len()),
            ));
        }
        let num = |c: usize| -> Result<f64, PlotError> {
            fields[c].parse::<f64>().map_err(|_| {
                parse_err(
                    path,
                    lineno,
                    format!("column `{}`: `{}` is not a number", cols[c], fields[c]),
                )
            })
        };
        run.t.push(num(c_t)?);
        run.x
            .push([num(c_x[0])?, num(c_x[1])?, num(c_x[2])?, num(c_x[3])?]);
        let a = fields[c_active].parse::<u32>().map_err(|_| {
            parse_err(
                path,
                lineno,
                format!("column `active`: `{}` is not an index", fields[c_active]),
            )
        })?;
        run.active.push(a);
        for (j, &c) in c_v.iter().enumerate() {
            run.v[j].push(num(c)?);
        }
        run.threshold.push(num(c_thr)?);
        run.torque.push(num(c_tq)?);
    }
    if run.t.is_empty() {
        return Err(parse_err(path, 2, "no samples"));
    }
    Ok(run)
}

fn parse_summary(text: &str, path: &Path, run: &mut Run) -> Result<(), PlotError> {
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| PlotError::Parse {
        path: path.to_path_buf(),
        line: Some(e.line()),
        msg: e.to_string(),
    })?;
    let bad = |msg: &str| PlotError::Parse {
        path: path.to_path_buf(),
        line: None,
        msg: msg.to_string(),
    };
    if !v.is_object() {
        return Err(bad("expected a JSON object"));
    }
    run.scenario = v["scenario"].as_str().unwrap_or_default().to_string();
    run.algorithm = v["algorithm"].as_u64().and_then(|a| u8::try_from(a).ok());
    run.detection_time_s = v["detection_time_s"].as_f64();
    run.onset_s = v["fault"]["onset_s"].as_f64();
    if let Some(sw) = v["switches"].as_array() {
        for s in sw {
            let time = s["time_s"]
                .as_f64()
                .ok_or_else(|| bad("switches[]: `time_s` missing or not a number"))?;
            let ctl = s["controller"].as_str().unwrap_or_default().to_string();
            let why = s["why"].as_str().unwrap_or_default().to_string();
            run.switches.push((time, ctl, why));
        }
    }
    if let Some(a) = run.algorithm {
        run.label = format!("Algorithm {a}");
    }
    Ok(())
}
