//! A run record (`trajectory.csv` + `summary.json`, written by `hil sim` / `hil run`) read back
//! for plotting, through the record's own types (`record::trajectory::Trajectory`,
//! `record::Summary`).

use std::path::{Path, PathBuf};

use record::trajectory::Trajectory;
use record::{RecordError, Summary};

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
    /// The state columns' names (the plant's state names, from the trajectory's header).
    pub states: Vec<String>,
    /// State per sample, in the order of [`Run::states`].
    pub x: Vec<Vec<f64>>,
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
        let tr = Trajectory::read(&csv_path)?;
        let summary = Summary::read(&json_path)?;
        let label = match summary.algorithm {
            Some(a) => format!("Algorithm {a}"),
            None => dir
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| dir.display().to_string()),
        };
        Ok(Run {
            label,
            dir: dir.to_path_buf(),
            scenario: summary.scenario,
            algorithm: summary.algorithm,
            states: tr.layout.states,
            t: tr.t,
            x: tr.x,
            active: tr.active,
            v: tr.v,
            threshold: tr.threshold,
            torque: tr.torque,
            detection_time_s: summary.detection_time_s,
            onset_s: summary.fault.map(|f| f.onset_s),
            switches: summary
                .switches
                .into_iter()
                .map(|w| (w.time_s, w.controller, w.why))
                .collect(),
        })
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

    /// The start times [s] of the bursts of late ticks: consecutive rows with no torque (NaN),
    /// which is how a real-time run records a tick the supervisor never saw (the row repeats
    /// the last state, V, threshold and torque are NaN), with the burst's length in rows.
    pub fn late_bursts(&self) -> Vec<(f64, usize)> {
        let mut out: Vec<(f64, usize)> = Vec::new();
        let mut in_burst = false;
        for (&t, u) in self.t.iter().zip(&self.torque) {
            match (u.is_nan(), in_burst) {
                (true, true) => out.last_mut().expect("a burst").1 += 1,
                (true, false) => out.push((t, 1)),
                _ => {}
            }
            in_burst = u.is_nan();
        }
        out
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

impl From<RecordError> for PlotError {
    fn from(e: RecordError) -> PlotError {
        match e {
            RecordError::Io { path, source } => PlotError::Io { path, source },
            RecordError::Parse { path, line, msg } => PlotError::Parse {
                path,
                line: line.map(|l| l as usize),
                msg,
            },
        }
    }
}
