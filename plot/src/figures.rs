//! The figures.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::latency::BudgetLine;
use crate::render::{
    de, decimate, draw_line, extent, finite_pieces, fmt_lin, fmt_log, font, log_pow_style,
    log_ticks, pad_linear, pad_log, render, run_style, Figure, Keyed, Line, Pattern, DASHED,
    DASH_DOT, DOTTED, PALETTE,
};
use crate::{PlotError, Run};

const GRID: RGBAColor = RGBAColor(0, 0, 0, 0.10);
const MARK_ONSET: RGBColor = RGBColor(117, 60, 160);
const MARK_DETECT: RGBColor = RGBColor(0, 0, 0);
const GREY: RGBColor = RGBColor(120, 120, 120);
/// Late ticks: a rug of marks along the bottom of the axes.
const MARK_LATE: RGBColor = RGBColor(204, 51, 17);
/// The rug's height, a fraction of the axes' height.
const RUG: f64 = 0.05;

const TITLE_PX: u32 = 30;
const CAPTION_PX: u32 = 24;
const DESC_PX: u32 = 22;
const TICK_PX: u32 = 19;
const LEGEND_PX: u32 = 19;

fn no_data(stem: &Path, msg: impl Into<String>) -> PlotError {
    PlotError::NoData {
        path: stem.to_path_buf(),
        msg: msg.into(),
    }
}

/// From the first sample to the end of the last sample period (the run's duration).
fn time_range(runs: &[&Run]) -> Option<(f64, f64)> {
    let ends = runs.iter().filter_map(|r| match r.t.as_slice() {
        [.., a, b] if (b - a).is_finite() && b > a => Some(b + (b - a)),
        [.., b] => Some(*b),
        [] => None,
    });
    let (lo, _) = extent(runs.iter().flat_map(|r| r.t.iter().copied()), false)?;
    let (_, hi) = extent(ends, false)?;
    if hi > lo {
        Some((lo, hi))
    } else {
        Some((lo, lo + 1.0))
    }
}

/// Vertical line at time `t` across the y range `(y0, y1)`.
fn vline(t: f64, (y0, y1): (f64, f64)) -> Vec<(f64, f64)> {
    vec![(t, y0), (t, y1)]
}

/// The legend item of a run's late ticks (none without any).
fn late_key(runs: &[&Run]) -> Option<(Key, String)> {
    let n: usize = runs
        .iter()
        .flat_map(|r| r.late_bursts())
        .map(|(_, len)| len)
        .sum();
    (n > 0).then(|| {
        (
            Key::Line(Line::new(MARK_LATE, 2, Pattern::Solid)),
            format!("late tick, no sample ({n}): a gap in the data"),
        )
    })
}

/// Marks every burst of `run`'s late ticks inside the time range `x` by a short vertical
/// line from `y_lo` up to `y_top`, the bottom of the axes (the data itself has a gap there).
fn late_rug<DB, CT>(
    chart: &mut ChartContext<'_, DB, CT>,
    run: &Run,
    x: (f64, f64),
    (y_lo, y_top): (f64, f64),
) -> Result<(), String>
where
    DB: DrawingBackend,
    CT: CoordTranslate<From = (f64, f64)>,
{
    for (t, _) in run.late_bursts() {
        if t >= x.0 && t <= x.1 {
            draw_line(
                chart,
                vec![(t, y_lo), (t, y_top)],
                Line::new(MARK_LATE, 2, Pattern::Solid),
            )?;
        }
    }
    Ok(())
}

/// Distinct values (to 1e-9) in order of appearance.
fn distinct(values: impl IntoIterator<Item = f64>) -> Vec<f64> {
    let mut out: Vec<f64> = Vec::new();
    for v in values {
        if v.is_finite() && !out.iter().any(|o| (o - v).abs() < 1e-9) {
            out.push(v);
        }
    }
    out
}

fn run_title(run: &Run) -> String {
    match (run.scenario.is_empty(), run.algorithm) {
        (false, Some(a)) if run.label == format!("Algorithm {a}") => {
            format!("{}, {}", run.scenario, run.label)
        }
        (false, _) => format!("{}, {}", run.scenario, run.label),
        (true, _) => run.label.clone(),
    }
}

/// A legend item: a line sample or a marker.
enum Key {
    Line(Line),
    Marker(Marker, RGBColor),
}

/// Draws a legend in its own band at the top of `area` (never over the data): items centred,
/// wrapped onto several rows if needed. Returns the rest of `area`.
fn key_band<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    items: &[(Key, String)],
) -> Result<DrawingArea<DB, Shift>, String> {
    const ROW_H: i32 = 34;
    let style = font(LEGEND_PX).pos(Pos::new(HPos::Left, VPos::Center));
    let (w, _) = area.dim_in_pixel();
    let sample = 40i32;
    let gap = 10i32;
    let sep = 34i32;
    let widths: Vec<i32> = items
        .iter()
        .map(|(_, l)| {
            let (tw, _) = area
                .estimate_text_size(l, &style)
                .unwrap_or((8 * l.len() as u32, 0));
            sample + gap + tw as i32
        })
        .collect();
    // Wrap into rows that fit.
    let mut rows: Vec<Vec<usize>> = vec![Vec::new()];
    let mut row_w = 0;
    for (i, &iw) in widths.iter().enumerate() {
        let empty = rows.last().is_some_and(|r| r.is_empty());
        let add = if empty { iw } else { iw + sep };
        if row_w + add > w as i32 - 40 && !empty {
            rows.push(vec![i]);
            row_w = iw;
        } else {
            rows.last_mut().expect("one row").push(i);
            row_w += add;
        }
    }
    let (band, rest) = area.split_vertically(ROW_H * rows.len() as i32 + 10);
    for (r, row) in rows.iter().enumerate() {
        if row.is_empty() {
            continue;
        }
        let total: i32 = row.iter().map(|&i| widths[i]).sum::<i32>() + sep * (row.len() as i32 - 1);
        let mut x = (w as i32 - total) / 2;
        let y = ROW_H * r as i32 + ROW_H / 2 + 4;
        for &i in row {
            let (key, label) = &items[i];
            match key {
                Key::Line(line) => band.draw(&line.sample::<DB>((x, y), sample)).map_err(de)?,
                Key::Marker(m, c) => band
                    .draw(&m.element::<DB>((x + sample / 2, y), *c))
                    .map_err(de)?,
            }
            band.draw(&Text::new(
                label.clone(),
                (x + sample + gap, y),
                style.clone(),
            ))
            .map_err(de)?;
            x += widths[i] + sep;
        }
    }
    Ok(rest)
}

/// Splits off a title band (if `title` is non-empty) and returns the rest.
fn title_band<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
) -> Result<DrawingArea<DB, Shift>, String> {
    if title.is_empty() {
        return Ok(root.clone());
    }
    let (band, rest) = root.split_vertically(TITLE_PX as i32 + 26);
    let (w, h) = band.dim_in_pixel();
    band.draw(&Text::new(
        title.to_string(),
        (w as i32 / 2, h as i32 / 2 + 4),
        font(TITLE_PX).pos(Pos::new(HPos::Center, VPos::Center)),
    ))
    .map_err(de)?;
    Ok(rest)
}

// ---- Fig. 2 ---------------------------------------------------------------------------------

struct Fig2<'a> {
    run: &'a Run,
    y: (f64, f64),
    x: (f64, f64),
}

/// The paper's Fig. 2 (fault detection): V of the active controller, V_active(t) =
/// V_{active(t)}(x(t)), and the detection threshold of law (6) (infinite values at detector
/// resets are left out) on a log axis; vertical markers at the fault onset, the detection and
/// (faint) every supervisor decision. Writes `<out_stem>.svg` and `<out_stem>.png`.
pub fn fig2(run: &Run, out_stem: &Path) -> Result<Vec<PathBuf>, PlotError> {
    let x = time_range(&[run]).ok_or_else(|| no_data(out_stem, "the run has no samples"))?;
    let va = (0..run.t.len()).map(|k| run.v_active(k));
    let (lo, hi) = extent(va.chain(run.threshold.iter().copied()), true)
        .ok_or_else(|| no_data(out_stem, "no finite positive V or threshold"))?;
    // Far below the peak V is numerical dust after convergence: show ten decades at most.
    let lo = lo.max(hi * 1e-10);
    let y = pad_log((lo, hi), 2.0);
    render(&Fig2 { run, y, x }, out_stem)
}

impl Figure for Fig2<'_> {
    fn size(&self) -> (u32, u32) {
        (1200, 760)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let run = self.run;
        root.fill(&WHITE).map_err(de)?;
        let area = title_band(root, &format!("Fault detection: {}", run_title(run)))?;
        let switch_line = Line::new(GREY, 1, DOTTED);
        let va_line = Line::new(PALETTE[0], 2, Pattern::Solid);
        let thr_line = Line::new(PALETTE[1], 2, DASHED);
        let onset_line = Line::new(MARK_ONSET, 2, DOTTED);
        let detect_line = Line::new(MARK_DETECT, 2, DASH_DOT);
        let mut keys = vec![
            (Key::Line(va_line), "V of the active controller".to_string()),
            (
                Key::Line(thr_line),
                "detection threshold, law (6)".to_string(),
            ),
        ];
        if let Some(t) = run.onset_s {
            keys.push((
                Key::Line(onset_line),
                format!("fault onset, t = {} s", fmt_lin(t)),
            ));
        }
        if let Some(t) = run.detection_time_s {
            keys.push((
                Key::Line(detect_line),
                format!("detection, t = {} s", fmt_lin(t)),
            ));
        }
        if !run.switches.is_empty() {
            keys.push((Key::Line(switch_line), "supervisor decision".to_string()));
        }
        keys.extend(late_key(&[run]));
        let area = key_band(&area, &keys)?;
        let (y0, y1) = self.y;
        let mut chart = ChartBuilder::on(&area)
            .margin_left(16)
            .margin_right(30)
            .margin_bottom(12)
            .margin_top(8)
            .x_label_area_size(64)
            .y_label_area_size(104)
            .build_cartesian_2d(
                self.x.0..self.x.1,
                Keyed {
                    inner: LogCoord::from((y0..y1).log_scale()),
                    keys: log_ticks(self.y),
                },
            )
            .map_err(de)?;
        let pow = log_pow_style(self.y);
        chart
            .configure_mesh()
            .x_desc("time t [s]")
            .y_desc("V(x) = xᵀHx")
            .x_labels(12)
            .x_label_formatter(&|v| fmt_lin(*v))
            .y_label_formatter(&|v| fmt_log(*v, pow))
            .label_style(font(TICK_PX))
            .axis_desc_style(font(DESC_PX))
            .bold_line_style(GRID)
            .light_line_style(TRANSPARENT)
            .draw()
            .map_err(de)?;

        let width = 2000;
        for t in distinct(run.switches.iter().map(|s| s.0)) {
            draw_line(&mut chart, vline(t, self.y), switch_line)?;
        }
        // A late tick has no V (NaN): a gap, not a drop to the bottom of the axes.
        let va: Vec<(f64, f64)> = (0..run.t.len())
            .map(|k| {
                let v = run.v_active(k);
                (run.t[k], if v.is_nan() { v } else { v.max(y0) })
            })
            .collect();
        for piece in finite_pieces(&va, true) {
            draw_line(&mut chart, decimate(&piece, width), va_line)?;
        }
        let thr: Vec<(f64, f64)> = run
            .t
            .iter()
            .zip(&run.threshold)
            .map(|(&t, &h)| (t, if h.is_finite() { h.max(y0) } else { h }))
            .collect();
        for piece in finite_pieces(&thr, true) {
            draw_line(&mut chart, decimate(&piece, width), thr_line)?;
        }
        if let Some(t) = run.onset_s {
            draw_line(&mut chart, vline(t, self.y), onset_line)?;
        }
        if let Some(t) = run.detection_time_s {
            draw_line(&mut chart, vline(t, self.y), detect_line)?;
        }
        late_rug(&mut chart, run, self.x, (y0, y0 * (y1 / y0).powf(RUG)))?;
        Ok(())
    }
}

// ---- Fig. 3 ---------------------------------------------------------------------------------

/// How a state column is labelled: (caption, axis description), from its name in the run
/// record (the trajectory's header, the plant model's state names). Names of the shipped
/// models get their words, symbol and unit; any other name is shown as it is (the record
/// carries no units).
fn state_label(name: &str) -> (String, String) {
    let known = match name {
        "theta_m" => Some(("motor position", "θ_m [rad]")),
        "omega_m" => Some(("motor velocity", "ω_m [rad/s]")),
        "theta_l" => Some(("link position", "θ_l [rad]")),
        "omega_l" => Some(("link/load velocity", "ω_l [rad/s]")),
        "phi" => Some(("shaft twist", "φ [rad]")),
        _ => None,
    };
    match known {
        Some((words, desc)) => (format!("{words} {name}"), desc.to_string()),
        None => (name.to_string(), name.to_string()),
    }
}

struct Fig3<'a> {
    runs: &'a [Run],
    x: (f64, f64),
    /// One panel per state, in the record's order.
    states: &'a [String],
    y: Vec<(f64, f64)>,
}

/// The paper's Fig. 3 (state trajectories): one panel per state of the run's plant, named as
/// its record names them (theta_m, omega_m, theta_l, omega_l for the flexible joint, in a
/// 2 x 2 grid), every run on the same axes (run i: colour i; solid, dash-dot, dotted like the
/// paper), one legend with the run labels above the grid, the fault onset marked. The runs
/// must have the same states.
pub fn fig3(runs: &[Run], out_stem: &Path) -> Result<Vec<PathBuf>, PlotError> {
    let Some(first) = runs.first() else {
        return Err(no_data(out_stem, "no runs"));
    };
    let states = &first.states;
    if let Some(r) = runs.iter().find(|r| &r.states != states) {
        return Err(no_data(
            out_stem,
            format!(
                "runs of different plants on one figure: states {:?} and {:?} ({})",
                states,
                r.states,
                r.dir.display()
            ),
        ));
    }
    if states.is_empty() {
        return Err(no_data(out_stem, "the runs have no state columns"));
    }
    let refs: Vec<&Run> = runs.iter().collect();
    let x = time_range(&refs).ok_or_else(|| no_data(out_stem, "the runs have no samples"))?;
    let mut y = Vec::with_capacity(states.len());
    for (j, name) in states.iter().enumerate() {
        let e = extent(
            runs.iter().flat_map(|r| r.x.iter().map(move |s| s[j])),
            false,
        )
        .ok_or_else(|| no_data(out_stem, format!("no finite {name}")))?;
        y.push(pad_linear(e, 0.06));
    }
    render(&Fig3 { runs, x, states, y }, out_stem)
}

impl Figure for Fig3<'_> {
    fn size(&self) -> (u32, u32) {
        (1400, 1000)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(de)?;
        let scen = distinct_strings(self.runs.iter().map(|r| r.scenario.as_str()));
        let title = if scen.len() == 1 && !scen[0].is_empty() {
            format!("State trajectories: {}", scen[0])
        } else {
            "State trajectories".to_string()
        };
        let area = title_band(root, &title)?;
        let onsets = distinct(self.runs.iter().filter_map(|r| r.onset_s));

        let mut keys: Vec<(Key, String)> = self
            .runs
            .iter()
            .enumerate()
            .map(|(i, r)| {
                let (c, p) = run_style(i);
                (Key::Line(Line::new(c, 3, p)), r.label.clone())
            })
            .collect();
        if !onsets.is_empty() {
            keys.push((Key::Line(Line::new(GREY, 2, DASHED)), "fault onset".into()));
        }
        let refs: Vec<&Run> = self.runs.iter().collect();
        keys.extend(late_key(&refs));
        let grid = key_band(&area, &keys)?;

        // Two columns (one for a single state), as many rows as needed.
        let n = self.states.len();
        let cols = n.min(2);
        let cells = grid.split_evenly((n.div_ceil(cols), cols));
        for (j, cell) in cells.iter().enumerate().take(n) {
            let (caption, desc) = state_label(&self.states[j]);
            let mut chart = ChartBuilder::on(cell)
                .caption(caption, font(CAPTION_PX))
                .margin(14)
                .x_label_area_size(56)
                .y_label_area_size(84)
                .build_cartesian_2d(self.x.0..self.x.1, self.y[j].0..self.y[j].1)
                .map_err(de)?;
            chart
                .configure_mesh()
                .x_desc("time t [s]")
                .y_desc(desc.as_str())
                .x_labels(8)
                .y_labels(7)
                .x_label_formatter(&|v| fmt_lin(*v))
                .y_label_formatter(&|v| fmt_lin(*v))
                .label_style(font(TICK_PX))
                .axis_desc_style(font(DESC_PX))
                .bold_line_style(GRID)
                .light_line_style(TRANSPARENT)
                .draw()
                .map_err(de)?;
            let (w, _) = cell.dim_in_pixel();
            for &t in &onsets {
                draw_line(&mut chart, vline(t, self.y[j]), Line::new(GREY, 2, DASHED))?;
            }
            // Zero line.
            if self.y[j].0 < 0.0 && self.y[j].1 > 0.0 {
                draw_line(
                    &mut chart,
                    vec![(self.x.0, 0.0), (self.x.1, 0.0)],
                    Line::new(RGBColor(0, 0, 0), 1, Pattern::Solid),
                )?;
            }
            for (i, r) in self.runs.iter().enumerate() {
                let (c, p) = run_style(i);
                let pts: Vec<(f64, f64)> = r.t.iter().zip(&r.x).map(|(&t, s)| (t, s[j])).collect();
                for piece in finite_pieces(&pts, false) {
                    draw_line(&mut chart, decimate(&piece, w as usize), Line::new(c, 2, p))?;
                }
            }
            let (lo, hi) = self.y[j];
            for r in self.runs {
                late_rug(&mut chart, r, self.x, (lo, lo + RUG * (hi - lo)))?;
            }
        }
        Ok(())
    }
}

fn distinct_strings<'a>(it: impl IntoIterator<Item = &'a str>) -> Vec<&'a str> {
    let mut seen = HashSet::new();
    it.into_iter().filter(|s| seen.insert(*s)).collect()
}

// ---- active controller ----------------------------------------------------------------------

#[derive(Clone, Copy, Debug, PartialEq)]
enum Marker {
    Triangle,
    Circle,
    Dot,
    Cross,
    Square,
}

impl Marker {
    fn of(why: &str) -> Marker {
        match why {
            "detected" => Marker::Triangle,
            "dwell-expired" => Marker::Circle,
            "accepted" => Marker::Dot,
            "pruned" => Marker::Cross,
            _ => Marker::Square,
        }
    }

    fn color(self) -> RGBColor {
        if self == Marker::Cross {
            RGBColor(200, 0, 0)
        } else {
            RGBColor(40, 40, 40)
        }
    }

    fn legend(self) -> &'static str {
        match self {
            Marker::Triangle => "detected",
            Marker::Circle => "dwell expired, switch",
            Marker::Dot => "accepted",
            Marker::Cross => "pruned",
            Marker::Square => "last candidate / other",
        }
    }

    fn element<DB: DrawingBackend>(
        self,
        at: (i32, i32),
        c: RGBColor,
    ) -> plotters::element::DynElement<'static, DB, (i32, i32)> {
        use plotters::element::IntoDynElement;
        let s = 8;
        match self {
            Marker::Triangle => TriangleMarker::new(at, s + 1, c.filled()).into_dyn(),
            Marker::Circle => Circle::new(at, s, c.stroke_width(2)).into_dyn(),
            Marker::Dot => Circle::new(at, s - 2, c.filled()).into_dyn(),
            Marker::Cross => Cross::new(at, s - 1, c.stroke_width(3)).into_dyn(),
            Marker::Square => Rectangle::new(
                [(at.0 - s + 2, at.1 - s + 2), (at.0 + s - 2, at.1 + s - 2)],
                c.filled(),
            )
            .into_dyn(),
        }
    }
}

/// The index i of "u<i>", if the name has that form.
fn controller_index(name: &str) -> Option<u32> {
    name.strip_prefix('u').and_then(|n| n.parse().ok())
}

struct Active<'a> {
    runs: &'a [Run],
    x: (f64, f64),
    m: u32,
}

/// The active controller over time (a step plot, one row per run, y axis u1..uM), with every
/// supervisor decision marked by its kind (detected, dwell expired, accepted, pruned, last
/// candidate) at the controller it names, and the fault onset / first detection as vertical
/// lines. The time axis ends a while (30 % of the elapsed time, at least 0.5 s) after the last
/// decision, or at the end of the run if that comes first.
pub fn active_controller(runs: &[Run], out_stem: &Path) -> Result<Vec<PathBuf>, PlotError> {
    if runs.is_empty() {
        return Err(no_data(out_stem, "no runs"));
    }
    let refs: Vec<&Run> = runs.iter().collect();
    let mut x = time_range(&refs).ok_or_else(|| no_data(out_stem, "the runs have no samples"))?;
    // Zoom on the switching: up to a while after the last decision (the controller is
    // constant from there on), the whole run if there is no decision.
    let marks = runs.iter().flat_map(|r| {
        r.switches
            .iter()
            .map(|s| s.0)
            .chain(r.detection_time_s)
            .chain(r.onset_s)
    });
    if let Some((_, last)) = extent(marks, false) {
        let end = last + (0.3 * (last - x.0)).max(0.5);
        // Round up to half a decade step of the span (3.92 -> 4).
        let unit = 10f64.powf((end - x.0).log10().floor()) / 2.0;
        let end = x.0 + ((end - x.0) / unit).ceil() * unit;
        if end < x.1 {
            x.1 = end;
        }
    }
    let m = runs
        .iter()
        .map(|r| {
            let a = r.active.iter().copied().max().unwrap_or(1);
            a.max(r.controllers() as u32)
        })
        .max()
        .unwrap_or(1)
        .max(1);
    render(&Active { runs, x, m }, out_stem)
}

impl Figure for Active<'_> {
    fn size(&self) -> (u32, u32) {
        let rows = self.runs.len() as u32;
        (1400, 130 + rows * (110 + 36 * self.m).min(420))
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(de)?;
        let scen = distinct_strings(self.runs.iter().map(|r| r.scenario.as_str()));
        let title = if scen.len() == 1 && !scen[0].is_empty() {
            format!("Active controller: {}", scen[0])
        } else {
            "Active controller".to_string()
        };
        let area = title_band(root, &title)?;

        let mut kinds: Vec<Marker> = Vec::new();
        for r in self.runs {
            for (_, _, why) in &r.switches {
                let k = Marker::of(why);
                if !kinds.contains(&k) {
                    kinds.push(k);
                }
            }
        }
        let mut keys: Vec<(Key, String)> = kinds
            .iter()
            .map(|k| (Key::Marker(*k, k.color()), k.legend().to_string()))
            .collect();
        if self.runs.iter().any(|r| r.onset_s.is_some()) {
            keys.push((
                Key::Line(Line::new(MARK_ONSET, 2, DOTTED)),
                "fault onset".into(),
            ));
        }
        if self.runs.iter().any(|r| r.detection_time_s.is_some()) {
            keys.push((
                Key::Line(Line::new(MARK_DETECT, 2, DASH_DOT)),
                "first detection".into(),
            ));
        }
        let refs: Vec<&Run> = self.runs.iter().collect();
        keys.extend(late_key(&refs));
        let rows_area = key_band(&area, &keys)?;

        let n = self.runs.len();
        let cells = rows_area.split_evenly((n, 1));
        let y = (0.4, self.m as f64 + 0.6);
        let ticks: Vec<f64> = (1..=self.m).map(f64::from).collect();
        for (i, (cell, run)) in cells.iter().zip(self.runs).enumerate() {
            let last = i + 1 == n;
            let (c, _) = run_style(i);
            let mut chart = ChartBuilder::on(cell)
                .caption(run.label.clone(), font(CAPTION_PX))
                .margin_left(14)
                .margin_right(30)
                .margin_top(6)
                .margin_bottom(6)
                .x_label_area_size(if last { 60 } else { 30 })
                .y_label_area_size(84)
                .build_cartesian_2d(
                    self.x.0..self.x.1,
                    Keyed {
                        inner: RangedCoordf64::from(y.0..y.1),
                        keys: ticks.clone(),
                    },
                )
                .map_err(de)?;
            let mut mesh = chart.configure_mesh();
            mesh.y_desc("controller")
                .x_labels(14)
                .x_label_formatter(&|v| fmt_lin(*v))
                .y_label_formatter(&|v| format!("u{}", v.round() as i64))
                .label_style(font(TICK_PX))
                .axis_desc_style(font(DESC_PX))
                .bold_line_style(GRID)
                .light_line_style(TRANSPARENT);
            if last {
                mesh.x_desc("time t [s]");
            }
            mesh.draw().map_err(de)?;

            if let Some(t) = run.onset_s {
                draw_line(&mut chart, vline(t, y), Line::new(MARK_ONSET, 2, DOTTED))?;
            }
            if let Some(t) = run.detection_time_s {
                draw_line(&mut chart, vline(t, y), Line::new(MARK_DETECT, 2, DASH_DOT))?;
            }
            // Step plot from the change points.
            let mut pts: Vec<(f64, f64)> = Vec::new();
            for (k, (&t, &a)) in run.t.iter().zip(&run.active).enumerate() {
                if k == 0 {
                    pts.push((t, a as f64));
                } else if a != run.active[k - 1] {
                    pts.push((t, run.active[k - 1] as f64));
                    pts.push((t, a as f64));
                }
            }
            if let (Some(&(_, a)), Some(&t_end)) = (pts.last(), run.t.last()) {
                pts.push((t_end, a));
            }
            draw_line(&mut chart, pts, Line::new(c, 3, Pattern::Solid))?;
            late_rug(&mut chart, run, self.x, (y.0, y.0 + RUG * (y.1 - y.0)))?;

            for (t, ctl, why) in &run.switches {
                if let Some(idx) = controller_index(ctl) {
                    let mk = Marker::of(why);
                    let col = mk.color();
                    let at = (*t, idx as f64);
                    chart
                        .draw_series(std::iter::once(
                            EmptyElement::at(at) + mk.element::<DB>((0, 0), col),
                        ))
                        .map_err(de)?;
                }
            }
        }
        Ok(())
    }
}

// ---- latency percentile spectrum ------------------------------------------------------------

struct Spectrum<'a> {
    series: &'a [(String, Vec<(f64, f64)>)],
    budgets: &'a [BudgetLine],
    title: &'a str,
    x: (f64, f64),
    y: (f64, f64),
}

/// Percentile of x = 1/(1-q): "99.9%".
fn percentile_label(x: f64) -> String {
    let p = 100.0 * (1.0 - 1.0 / x);
    let mut s = format!("{p:.6}");
    while s.ends_with('0') {
        s.pop();
    }
    if s.ends_with('.') {
        s.pop();
    }
    format!("{s}%")
}

/// Latency percentile spectrum (the HdrHistogram style): for each series, the latency [us]
/// at quantile q (in [0, 1)) against 1/(1-q) on a log axis labelled 50 %, 90 %, 99 %, 99.9 %,
/// ...; latency on a log axis. Points with q outside [0, 1) or a non-positive value are left
/// out. Writes `<out_stem>.svg` and `<out_stem>.png`.
pub fn percentile_spectrum(
    series: &[(String, Vec<(f64, f64)>)],
    title: &str,
    out_stem: &Path,
) -> Result<Vec<PathBuf>, PlotError> {
    percentile_spectrum_with_budget(series, &[], title, out_stem)
}

/// [`percentile_spectrum`] with budget lines (label, quantile q, µs): horizontal, from the
/// column of q to the right end (the latencies at q and above must stay below it).
pub fn percentile_spectrum_with_budget(
    series: &[(String, Vec<(f64, f64)>)],
    budgets: &[BudgetLine],
    title: &str,
    out_stem: &Path,
) -> Result<Vec<PathBuf>, PlotError> {
    let ok = |&(q, v): &(f64, f64)| (0.0..1.0).contains(&q) && v.is_finite() && v > 0.0;
    let xs = series
        .iter()
        .flat_map(|(_, p)| p.iter().filter(|p| ok(p)).map(|&(q, _)| 1.0 / (1.0 - q)));
    let (xlo, xhi) =
        extent(xs, true).ok_or_else(|| no_data(out_stem, "no valid (q, value) point"))?;
    let ys = series
        .iter()
        .flat_map(|(_, p)| p.iter().filter(|p| ok(p)).map(|&(_, v)| v))
        .chain(budgets.iter().map(|(_, _, v)| *v));
    let (ylo, yhi) =
        extent(ys, true).ok_or_else(|| no_data(out_stem, "no valid (q, value) point"))?;
    // At least up to the 99 % column so the axis reads as percentiles.
    let x = (xlo.clamp(1.0, 2.0), (xhi * 1.5).max(100.0));
    let y = pad_log((ylo, yhi), 1.6);
    render(
        &Spectrum {
            series,
            budgets,
            title,
            x,
            y,
        },
        out_stem,
    )
}

impl Figure for Spectrum<'_> {
    fn size(&self) -> (u32, u32) {
        (1200, 760)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(de)?;
        let area = title_band(root, self.title)?;
        let lines: Vec<Line> = (0..self.series.len())
            .map(|i| {
                let pat = if i < PALETTE.len() {
                    Pattern::Solid
                } else {
                    DASHED
                };
                Line::new(run_style(i).0, 2, pat)
            })
            .collect();
        let budget_line = Line::new(MARK_LATE, 2, DASHED);
        let keys: Vec<(Key, String)> = self
            .series
            .iter()
            .zip(&lines)
            .map(|((l, _), line)| (Key::Line(*line), l.clone()))
            .chain(
                self.budgets
                    .iter()
                    .map(|(l, _, _)| (Key::Line(budget_line), l.clone())),
            )
            .collect();
        let area = key_band(&area, &keys)?;
        // 50 %, 90 %, 99 %, ... (0 % at x = 1 is the axis origin, left unlabelled).
        let mut ticks: Vec<f64> = vec![2.0];
        let mut d = 10.0;
        while d <= self.x.1 {
            ticks.push(d);
            d *= 10.0;
        }
        ticks.retain(|&t| t >= self.x.0 && t <= self.x.1);
        let mut chart = ChartBuilder::on(&area)
            .margin_left(16)
            .margin_right(64)
            .margin_bottom(12)
            .margin_top(8)
            .x_label_area_size(64)
            .y_label_area_size(104)
            .build_cartesian_2d(
                Keyed {
                    inner: LogCoord::from((self.x.0..self.x.1).log_scale()),
                    keys: ticks,
                },
                Keyed {
                    inner: LogCoord::from((self.y.0..self.y.1).log_scale()),
                    keys: log_ticks(self.y),
                },
            )
            .map_err(de)?;
        let pow = log_pow_style(self.y);
        chart
            .configure_mesh()
            .x_desc("percentile")
            .y_desc("latency [µs]")
            .x_label_formatter(&|v| percentile_label(*v))
            .y_label_formatter(&|v| fmt_log(*v, pow))
            .label_style(font(TICK_PX))
            .axis_desc_style(font(DESC_PX))
            .bold_line_style(GRID)
            .light_line_style(TRANSPARENT)
            .draw()
            .map_err(de)?;
        for ((_, pts), line) in self.series.iter().zip(&lines) {
            let mut p: Vec<(f64, f64)> = pts
                .iter()
                .filter(|&&(q, v)| (0.0..1.0).contains(&q) && v.is_finite() && v > 0.0)
                .map(|&(q, v)| (1.0 / (1.0 - q), v))
                .collect();
            p.sort_by(|a, b| a.0.total_cmp(&b.0));
            if p.len() == 1 {
                p.push(p[0]);
            }
            let marks: Vec<(f64, f64)> = p.clone();
            draw_line(&mut chart, p, *line)?;
            chart
                .draw_series(
                    marks
                        .into_iter()
                        .map(|at| Circle::new(at, 4, line.color.filled())),
                )
                .map_err(de)?;
        }
        for (_, q, us) in self.budgets {
            let from = (1.0 / (1.0 - q)).clamp(self.x.0, self.x.1);
            draw_line(&mut chart, vec![(from, *us), (self.x.1, *us)], budget_line)?;
        }
        Ok(())
    }
}

// ---- the latency of a real-time run ---------------------------------------------------------

/// The round-trip percentile spectrum of every real-time run of `runs` (p50 ... p99.999 and
/// the max, from each run's `plant-emulator.hlog`), with the budget lines of the first one's
/// verdict; `Ok(None)` when no run has a `.hlog` (simulations). Writes `<out_stem>.svg` and
/// `<out_stem>.png`.
pub fn latency(runs: &[Run], out_stem: &Path) -> Result<Option<Vec<PathBuf>>, PlotError> {
    let mut series = Vec::new();
    let mut budgets: Option<Vec<BudgetLine>> = None;
    for r in runs {
        let Some(rt) = crate::latency::round_trip(&r.dir)? else {
            continue;
        };
        if budgets.is_none() {
            budgets = Some(crate::latency::budget(&r.dir)?);
        }
        let label = format!(
            "{}: {} round trips, max {} µs",
            r.label,
            rt.count,
            fmt_lin(rt.max_us)
        );
        series.push((label, rt.points));
    }
    let Some(budgets) = budgets else {
        return Ok(None);
    };
    let scen = distinct_strings(runs.iter().map(|r| r.scenario.as_str()));
    let title = match scen.as_slice() {
        [one] if !one.is_empty() => format!("Round trip (state out to torque in): {one}"),
        _ => "Round trip (state out to torque in)".to_string(),
    };
    percentile_spectrum_with_budget(&series, &budgets, &title, out_stem).map(Some)
}

// ---- everything -----------------------------------------------------------------------------

/// A label made safe as a file name: `Algorithm 1` -> `algorithm-1`.
fn file_label(label: &str) -> String {
    let mut s = String::new();
    for c in label.chars() {
        if c.is_ascii_alphanumeric() {
            s.push(c.to_ascii_lowercase());
        } else if !s.ends_with('-') {
            s.push('-');
        }
    }
    let s = s.trim_matches('-').to_string();
    if s.is_empty() {
        "run".into()
    } else {
        s
    }
}

/// Every figure of `runs` into `out_dir` (created if missing): `fig2` (the first run),
/// `fig2-<label>` for each run when there are several, `fig3`, `active`, and `latency` when a
/// run is a real-time one (has a `.hlog`); each as .svg and .png. Returns every file written.
pub fn all(runs: &[Run], out_dir: &Path) -> Result<Vec<PathBuf>, PlotError> {
    if runs.is_empty() {
        return Err(no_data(out_dir, "no runs"));
    }
    std::fs::create_dir_all(out_dir).map_err(|source| PlotError::Io {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let mut files = fig2(&runs[0], &out_dir.join("fig2"))?;
    if runs.len() > 1 {
        let mut used = HashSet::new();
        for r in runs {
            let base = file_label(&r.label);
            let mut name = base.clone();
            let mut n = 2;
            while !used.insert(name.clone()) {
                name = format!("{base}-{n}");
                n += 1;
            }
            files.extend(fig2(r, &out_dir.join(format!("fig2-{name}")))?);
        }
    }
    files.extend(fig3(runs, &out_dir.join("fig3"))?);
    files.extend(active_controller(runs, &out_dir.join("active"))?);
    files.extend(
        latency(runs, &out_dir.join("latency"))?
            .into_iter()
            .flatten(),
    );
    Ok(files)
}
