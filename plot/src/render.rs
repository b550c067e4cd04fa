//! Backend plumbing: the embedded font, one figure drawn into SVG and PNG, line styles,
//! number formatting, decimation.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint};
use plotters::coord::Shift;
use plotters::element::{DashedPathElement, DynElement, IntoDynElement, PathElement};
use plotters::prelude::*;

use crate::{with_ext, PlotError};

/// The font family every text style uses; the embedded TTF is registered under it.
pub const FAMILY: &str = "sans-serif";

static FONT_TTF: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Registers DejaVu Sans for every family plotters might ask for (once per process).
pub fn ensure_font() -> Result<(), PlotError> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        for family in ["sans-serif", "serif", "monospace"] {
            plotters::style::register_font(family, FontStyle::Normal, FONT_TTF)
                .map_err(|_| format!("DejaVuSans.ttf is not a valid font ({family})"))?;
        }
        Ok(())
    })
    .clone()
    .map_err(PlotError::Font)
}

/// A figure drawable on any backend. Errors are backend errors turned into text.
pub trait Figure {
    fn size(&self) -> (u32, u32);
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>;
}

pub fn de<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Draws `fig` into `<stem>.svg` and `<stem>.png`; returns both paths.
pub fn render(fig: &impl Figure, stem: &Path) -> Result<Vec<PathBuf>, PlotError> {
    ensure_font()?;
    if let Some(parent) = stem.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|source| PlotError::Io {
            path: parent.to_path_buf(),
            source,
        })?;
    }
    let size = fig.size();
    let svg = with_ext(stem, "svg");
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        let r = fig
            .draw(&root)
            .and_then(|_| root.present().map_err(de))
            .map_err(|msg| PlotError::Draw {
                path: svg.clone(),
                msg,
            });
        r?;
    }
    let png = with_ext(stem, "png");
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        let r = fig
            .draw(&root)
            .and_then(|_| root.present().map_err(de))
            .map_err(|msg| PlotError::Draw {
                path: png.clone(),
                msg,
            });
        r?;
    }
    Ok(vec![svg, png])
}

// ---- styles -------------------------------------------------------------------------------

/// Colour-blind-safe palette (Okabe-Ito), then repeats.
pub const PALETTE: [RGBColor; 7] = [
    RGBColor(0, 114, 178),   // blue
    RGBColor(213, 94, 0),    // vermillion
    RGBColor(0, 158, 115),   // bluish green
    RGBColor(204, 121, 167), // reddish purple
    RGBColor(230, 159, 0),   // orange
    RGBColor(86, 180, 233),  // sky blue
    RGBColor(0, 0, 0),       // black
];

/// Line pattern: solid, dashed or dotted (dash length, gap in pixels).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pattern {
    Solid,
    Dash(u32, u32),
}

pub const DASHED: Pattern = Pattern::Dash(12, 6);
pub const DOTTED: Pattern = Pattern::Dash(3, 5);
pub const DASH_DOT: Pattern = Pattern::Dash(16, 5);

/// Paper convention for several runs: solid, dash(-dot), dotted, then repeat.
pub fn run_style(i: usize) -> (RGBColor, Pattern) {
    let pat = match i % 3 {
        0 => Pattern::Solid,
        1 => DASH_DOT,
        _ => DOTTED,
    };
    (PALETTE[i % PALETTE.len()], pat)
}

#[derive(Clone, Copy, Debug)]
pub struct Line {
    pub color: RGBColor,
    pub width: u32,
    pub pattern: Pattern,
}

impl Line {
    pub fn new(color: RGBColor, width: u32, pattern: Pattern) -> Line {
        Line {
            color,
            width,
            pattern,
        }
    }
    pub fn shape(&self) -> ShapeStyle {
        self.color.stroke_width(self.width)
    }
    /// A short horizontal sample of this line starting at `(x, y)` (legends).
    pub fn sample<DB: DrawingBackend>(
        &self,
        (x, y): (i32, i32),
        len: i32,
    ) -> DynElement<'static, DB, (i32, i32)> {
        let pts = vec![(x, y), (x + len, y)];
        match self.pattern {
            Pattern::Solid => PathElement::new(pts, self.shape()).into_dyn(),
            Pattern::Dash(d, g) => DashedPathElement::new(pts, d, g, self.shape()).into_dyn(),
        }
    }
}

/// Draws a polyline in data coordinates.
pub fn draw_line<DB, CT>(
    chart: &mut ChartContext<'_, DB, CT>,
    pts: Vec<(f64, f64)>,
    line: Line,
) -> Result<(), String>
where
    DB: DrawingBackend,
    CT: CoordTranslate<From = (f64, f64)>,
{
    if pts.len() < 2 {
        return Ok(());
    }
    match line.pattern {
        Pattern::Solid => chart
            .draw_series(LineSeries::new(pts, line.shape()))
            .map_err(de)?,
        Pattern::Dash(d, g) => chart
            .draw_series(DashedLineSeries::new(pts, d, g, line.shape()))
            .map_err(de)?,
    };
    Ok(())
}

/// Text style of the given pixel size in the embedded font.
pub fn font(size: u32) -> TextStyle<'static> {
    TextStyle::from((FAMILY, f64::from(size)).into_font())
}

/// An axis with the tick positions given (e.g. u1..uM, or the 50 %, 90 %, 99 % columns)
/// that still accepts a label formatter (plotters' own `WithKeyPoints` does not).
pub struct Keyed<R: Ranged<ValueType = f64>> {
    pub inner: R,
    pub keys: Vec<f64>,
}

impl<R: Ranged<ValueType = f64>> Ranged for Keyed<R> {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;
    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.inner.map(value, limit)
    }
    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            self.keys.clone()
        }
    }
    fn range(&self) -> std::ops::Range<f64> {
        self.inner.range()
    }
    fn axis_pixel_range(&self, limit: (i32, i32)) -> std::ops::Range<i32> {
        self.inner.axis_pixel_range(limit)
    }
}

// ---- numbers --------------------------------------------------------------------------------

const SUPERSCRIPT: [char; 10] = ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'];

fn superscript(n: i32) -> String {
    let mut s = String::new();
    if n < 0 {
        s.push('⁻');
    }
    for c in n.unsigned_abs().to_string().chars() {
        s.push(SUPERSCRIPT[c as usize - '0' as usize]);
    }
    s
}

/// Whether a log axis over `(lo, hi)` is labelled 10ⁿ (else plain numbers).
pub fn log_pow_style((lo, hi): (f64, f64)) -> bool {
    !(lo >= 0.01 && hi < 1e4)
}

/// Tick positions of a log axis: 1, 2, 5 per decade over up to three decades, else every
/// decade (every k-th decade beyond twelve).
pub fn log_ticks((lo, hi): (f64, f64)) -> Vec<f64> {
    if !(lo > 0.0 && hi > lo) {
        return Vec::new();
    }
    let e0 = lo.log10().floor() as i32;
    let e1 = hi.log10().ceil() as i32;
    let decades = e1 - e0;
    let mut out = Vec::new();
    if decades <= 3 {
        for e in e0..=e1 {
            for m in [1.0, 2.0, 5.0] {
                out.push(m * 10f64.powi(e));
            }
        }
    } else {
        let step = (decades + 11) / 12;
        let mut e = e0;
        while e <= e1 {
            out.push(10f64.powi(e));
            e += step;
        }
    }
    out.retain(|&v| v >= lo * (1.0 - 1e-9) && v <= hi * (1.0 + 1e-9));
    out
}

/// Log-axis tick label: 10ⁿ / 2·10ⁿ in the power style, the plain number otherwise.
pub fn fmt_log(v: f64, pow: bool) -> String {
    if !(v.is_finite() && v > 0.0) {
        return String::new();
    }
    if !pow {
        return fmt_plain(v);
    }
    let e = v.log10().floor();
    let m = v / 10f64.powf(e);
    let (m, e) = if m >= 9.9995 { (1.0, e + 1.0) } else { (m, e) };
    let e = e as i32;
    if (m - 1.0).abs() < 1e-3 {
        format!("10{}", superscript(e))
    } else {
        format!(
            "{}·10{}",
            fmt_plain((m * 1000.0).round() / 1000.0),
            superscript(e)
        )
    }
}

/// Shortest decimal of a tick value (no float noise such as 0.30000000000000004).
pub fn fmt_plain(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    for d in 0..7 {
        let s = format!("{v:.d$}");
        if let Ok(p) = s.parse::<f64>() {
            if (p - v).abs() <= 1e-9 * v.abs().max(1e-12) {
                return s;
            }
        }
    }
    format!("{v:.3e}")
}

/// Linear-axis tick label.
pub fn fmt_lin(v: f64) -> String {
    if v.abs() < 1e-12 {
        return "0".into();
    }
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.to_string()
    }
}

// ---- data helpers ---------------------------------------------------------------------------

/// Reduces a long series to at most ~4 points per bucket (first, min, max, last in time
/// order), keeping every peak visible; short series are returned as they are.
pub fn decimate(pts: &[(f64, f64)], buckets: usize) -> Vec<(f64, f64)> {
    if buckets == 0 || pts.len() <= 4 * buckets {
        return pts.to_vec();
    }
    let per = pts.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(4 * buckets + 1);
    for chunk in pts.chunks(per) {
        let (mut imin, mut imax) = (0, 0);
        for (i, p) in chunk.iter().enumerate() {
            if p.1 < chunk[imin].1 {
                imin = i;
            }
            if p.1 > chunk[imax].1 {
                imax = i;
            }
        }
        let mut idx = [0, imin, imax, chunk.len() - 1];
        idx.sort_unstable();
        let mut last = usize::MAX;
        for i in idx {
            if i != last {
                out.push(chunk[i]);
                last = i;
            }
        }
    }
    out
}

/// Splits a series at non-finite values (and, with `positive`, at values <= 0) into
/// contiguous finite pieces.
pub fn finite_pieces(pts: &[(f64, f64)], positive: bool) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    let mut cur = Vec::new();
    for &(x, y) in pts {
        if x.is_finite() && y.is_finite() && (!positive || y > 0.0) {
            cur.push((x, y));
        } else if !cur.is_empty() {
            out.push(std::mem::take(&mut cur));
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// Min and max of the finite values (and positive, if asked); None if there are none.
pub fn extent(values: impl IntoIterator<Item = f64>, positive: bool) -> Option<(f64, f64)> {
    let mut r: Option<(f64, f64)> = None;
    for v in values {
        if !v.is_finite() || (positive && v <= 0.0) {
            continue;
        }
        r = Some(match r {
            None => (v, v),
            Some((lo, hi)) => (lo.min(v), hi.max(v)),
        });
    }
    r
}

/// A padded linear range that never collapses to a point.
pub fn pad_linear((lo, hi): (f64, f64), frac: f64) -> (f64, f64) {
    let span = hi - lo;
    if span <= f64::EPSILON * hi.abs().max(1.0) {
        let d = if hi.abs() > 0.0 { 0.1 * hi.abs() } else { 1.0 };
        return (lo - d, hi + d);
    }
    (lo - frac * span, hi + frac * span)
}

/// A padded log range (factors), never collapsing to a point.
pub fn pad_log((lo, hi): (f64, f64), factor: f64) -> (f64, f64) {
    if hi / lo < 1.0 + 1e-9 {
        return (lo / 10.0, hi * 10.0);
    }
    (lo / factor, hi * factor)
}
