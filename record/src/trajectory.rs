//! `trajectory.csv`: one row per recorded tick,
//!
//! ```text
//! time_s,<state names>,active,V1,...,VM,threshold,torque
//! ```
//!
//! `time_s` is the tick's time `k / rate` at nanosecond resolution with trailing zeros
//! dropped (`0.059`, as a user reads it, not `0.059000000000000004` from `k * dt`); the
//! states, `V_i(x)`, the threshold of law (6) and the applied torque are floats in shortest
//! round-trip form (Rust's `{:?}`: `4e-103`, `0.5`, `-3.0`, `inf`, `NaN`); `active` is the active
//! controller, 1-based. The state columns are named by the caller ([`Layout::new`]): the
//! plant model's state names, today the flexible joint's `theta_m,omega_m,theta_l,omega_l`.
//!
//! [`Writer`] writes rows, [`Reader`] streams them back (for a comparison that stops at the
//! first difference), [`Trajectory::read`] collects a whole file (for plots). Every row is
//! at most [`max_line_len`] bytes.

use std::fmt::Write as _;
use std::io;
use std::path::{Path, PathBuf};

use serde::ser::{SerializeTuple, Serializer};
use serde::Serialize;

use crate::RecordError;

/// The flexible-joint manipulator's state names, in the order of its state vector.
pub const FLEXIBLE_JOINT_STATES: [&str; 4] = ["theta_m", "omega_m", "theta_l", "omega_l"];

/// The longest a CSV field can be: a time (at most 9 decimals) or a float in shortest
/// round-trip form (`-2.2250738585072014e-308` is 24 characters).
pub const MAX_FIELD: usize = 24;

/// The longest a line of `n_states` states and `m` controllers can be (without the newline).
pub fn max_line_len_for(n_states: usize, m: usize) -> usize {
    // time, the states, active (<= 3 digits), m values, threshold, torque, and the commas.
    let floats = 1 + n_states + m + 2;
    floats * MAX_FIELD + 3 + floats
}

/// The longest a line of the flexible joint (4 states) with `m` controllers can be.
pub fn max_line_len(m: usize) -> usize {
    max_line_len_for(FLEXIBLE_JOINT_STATES.len(), m)
}

/// Whether the trajectory keeps tick `k` when recording every `every` ticks (`0` counts as 1).
pub fn keep_row(tick: u64, every: u64) -> bool {
    tick.is_multiple_of(every.max(1))
}

/// The columns of a trajectory: the state names and the number of controllers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Layout {
    pub states: Vec<String>,
    pub controllers: usize,
}

impl Layout {
    pub fn new<S: AsRef<str>>(states: &[S], controllers: usize) -> Layout {
        Layout {
            states: states.iter().map(|s| s.as_ref().to_string()).collect(),
            controllers,
        }
    }

    /// The flexible joint's layout for `m` controllers.
    pub fn flexible_joint(m: usize) -> Layout {
        Layout::new(&FLEXIBLE_JOINT_STATES, m)
    }

    /// The header's column names.
    pub fn header(&self) -> Vec<String> {
        let mut h = Vec::with_capacity(self.states.len() + self.controllers + 4);
        h.push("time_s".to_string());
        h.extend(self.states.iter().cloned());
        h.push("active".to_string());
        h.extend((1..=self.controllers).map(|i| format!("V{i}")));
        h.push("threshold".to_string());
        h.push("torque".to_string());
        h
    }

    /// The longest a line of this layout can be.
    pub fn max_line_len(&self) -> usize {
        max_line_len_for(self.states.len(), self.controllers)
    }

    /// The layout a header describes: `time_s`, the states up to `active`, then `V1..VM`,
    /// `threshold`, `torque`, in that order.
    fn from_header(header: &csv::StringRecord, path: &Path) -> Result<Layout, RecordError> {
        let bad = |msg: String| RecordError::parse(path, Some(1), msg);
        let cols: Vec<&str> = header.iter().map(str::trim).collect();
        if cols.first() != Some(&"time_s") {
            return Err(bad(format!(
                "missing column `time_s`: the header must start with it, got `{}`",
                cols.first().unwrap_or(&"")
            )));
        }
        let active = cols
            .iter()
            .position(|c| *c == "active")
            .ok_or_else(|| bad("missing column `active`".into()))?;
        let states: Vec<String> = cols[1..active].iter().map(|s| s.to_string()).collect();
        if states.is_empty() {
            return Err(bad("no state columns between `time_s` and `active`".into()));
        }
        let mut controllers = 0;
        while cols.get(active + 1 + controllers) == Some(&format!("V{}", controllers + 1).as_str())
        {
            controllers += 1;
        }
        if controllers == 0 {
            return Err(bad("no V1..VM columns after `active`".into()));
        }
        let rest = &cols[active + 1 + controllers..];
        for (i, want) in ["threshold", "torque"].iter().enumerate() {
            if rest.get(i) != Some(want) {
                return Err(bad(format!(
                    "missing column `{want}` after V{controllers}{}",
                    rest.get(i)
                        .map_or(String::new(), |c| format!(", got `{c}`"))
                )));
            }
        }
        if rest.len() > 2 {
            return Err(bad(format!("unexpected column `{}`", rest[2])));
        }
        Ok(Layout {
            states,
            controllers,
        })
    }

    fn column(&self, field: usize) -> String {
        self.header()
            .get(field)
            .cloned()
            .unwrap_or_else(|| format!("#{}", field + 1))
    }
}

/// One row to write, borrowed from the executor's own row type.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row<'a> {
    pub time_s: f64,
    /// The state, one value per state column.
    pub x: &'a [f64],
    /// Active controller, 0-based (written 1-based).
    pub active: usize,
    /// `V_i(x)` of every controller, one value per `V` column.
    pub v: &'a [f64],
    pub threshold: f64,
    pub torque: f64,
}

/// A time in seconds at nanosecond resolution, trailing zeros dropped; a time that is not
/// finite or not below 1e9 s falls back to the shortest round-trip form.
struct Time(f64);

impl Serialize for Time {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let t = self.0;
        if !(t.is_finite() && t.abs() < 1e9) {
            return Float(t).serialize(s);
        }
        let mut buf = StackStr::<32>::new();
        let _ = write!(buf, "{t:.9}");
        let text = buf.as_str();
        let text = text.trim_end_matches('0').trim_end_matches('.');
        let text = match text {
            "" | "-0" => "0",
            t => t,
        };
        s.serialize_str(text)
    }
}

/// A fixed-capacity string on the stack (formatting a field allocates nothing).
struct StackStr<const N: usize> {
    buf: [u8; N],
    len: usize,
}

impl<const N: usize> StackStr<N> {
    fn new() -> Self {
        StackStr {
            buf: [0; N],
            len: 0,
        }
    }

    fn as_str(&self) -> &str {
        std::str::from_utf8(&self.buf[..self.len]).unwrap_or("")
    }
}

impl<const N: usize> std::fmt::Write for StackStr<N> {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        let end = self.len + s.len();
        if end > N {
            return Err(std::fmt::Error);
        }
        self.buf[self.len..end].copy_from_slice(s.as_bytes());
        self.len = end;
        Ok(())
    }
}

/// A float in Rust's shortest round-trip form (`{:?}`: `4e-103`, `1e20`, `0.5`, `-3.0`,
/// `-8.271908765400404e-5`, `inf`, `NaN`), formatted on the stack. csv's own (ryu) is also
/// shortest round-trip but writes `1e-5..1e-4` without an exponent, two characters longer;
/// this keeps the files byte for byte what `hil` wrote before the record crate.
struct Float(f64);

impl Serialize for Float {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut buf = StackStr::<32>::new();
        let _ = write!(buf, "{:?}", self.0);
        s.serialize_str(buf.as_str())
    }
}

/// A slice of floats, one field each.
struct Floats<'a>(&'a [f64]);

impl Serialize for Floats<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeSeq;
        let mut seq = s.serialize_seq(Some(self.0.len()))?;
        for v in self.0 {
            seq.serialize_element(&Float(*v))?;
        }
        seq.end()
    }
}

/// A row as csv serializes it: a tuple whose slices become one field per value.
struct Line<'r, 'a>(&'r Row<'a>);

impl Serialize for Line<'_, '_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let r = self.0;
        let mut t = s.serialize_tuple(6)?;
        t.serialize_element(&Time(r.time_s))?;
        t.serialize_element(&Floats(r.x))?;
        t.serialize_element(&(r.active as u64 + 1))?;
        t.serialize_element(&Floats(r.v))?;
        t.serialize_element(&Float(r.threshold))?;
        t.serialize_element(&Float(r.torque))?;
        t.end()
    }
}

/// Writes `trajectory.csv` row by row (the header first).
pub struct Writer<W: io::Write> {
    csv: csv::Writer<W>,
    layout: Layout,
    path: PathBuf,
}

impl Writer<std::fs::File> {
    /// Creates `path` and writes the header.
    pub fn create(path: &Path, layout: Layout) -> Result<Self, RecordError> {
        let file = std::fs::File::create(path).map_err(|e| RecordError::io(path, e))?;
        Writer::new(file, layout, path)
    }
}

impl<W: io::Write> Writer<W> {
    /// A writer on `w` (buffered by csv); `path` names it in errors. Writes the header.
    pub fn new(w: W, layout: Layout, path: &Path) -> Result<Self, RecordError> {
        // No automatic header: csv derives headers from struct fields, ours come from the
        // layout (the state names and the number of controllers).
        let mut csv = csv::WriterBuilder::new().has_headers(false).from_writer(w);
        csv.write_record(layout.header())
            .map_err(|e| RecordError::csv(path, e))?;
        Ok(Writer {
            csv,
            layout,
            path: path.to_path_buf(),
        })
    }

    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// Writes one row; its state and `V` counts must match the layout.
    pub fn write(&mut self, row: &Row) -> Result<(), RecordError> {
        if row.x.len() != self.layout.states.len() || row.v.len() != self.layout.controllers {
            return Err(RecordError::parse(
                &self.path,
                None,
                format!(
                    "a row of {} states and {} V values in a layout of {} and {}",
                    row.x.len(),
                    row.v.len(),
                    self.layout.states.len(),
                    self.layout.controllers
                ),
            ));
        }
        self.csv
            .serialize(Line(row))
            .map_err(|e| RecordError::csv(&self.path, e))
    }

    /// Pushes what is buffered to the file (a killed writer loses at most what came since).
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.csv.flush().map_err(|e| RecordError::io(&self.path, e))
    }

    /// Flushes and returns the inner writer.
    pub fn finish(self) -> Result<W, RecordError> {
        let path = self.path;
        self.csv
            .into_inner()
            .map_err(|e| RecordError::io(&path, io::Error::other(e.to_string())))
    }
}

/// Writes a whole trajectory to `path`: the rows whose tick `keep` accepts.
pub fn write_all<'a>(
    path: &Path,
    layout: Layout,
    rows: impl IntoIterator<Item = Row<'a>>,
) -> Result<(), RecordError> {
    let file = std::fs::File::create(path).map_err(|e| RecordError::io(path, e))?;
    let mut w = Writer::new(io::BufWriter::new(file), layout, path)?;
    for r in rows {
        w.write(&r)?;
    }
    w.flush()
}

/// One row read back.
#[derive(Debug, Clone, PartialEq)]
pub struct RowOwned {
    /// The line it was read from (1-based; the header is line 1).
    pub line: u64,
    pub time_s: f64,
    pub x: Vec<f64>,
    /// Active controller, 1-based as written.
    pub active: u32,
    pub v: Vec<f64>,
    pub threshold: f64,
    pub torque: f64,
}

impl RowOwned {
    /// The tick of this row at `rate_hz` (`round(time_s rate)`), `None` for a negative or
    /// non-finite time.
    pub fn tick(&self, rate_hz: f64) -> Option<u64> {
        let t = self.time_s;
        (t.is_finite() && t >= 0.0).then(|| (t * rate_hz).round() as u64)
    }
}

/// Streams the rows of a trajectory file.
pub struct Reader {
    csv: csv::Reader<std::fs::File>,
    layout: Layout,
    path: PathBuf,
    record: csv::StringRecord,
}

impl Reader {
    /// Opens `path` and reads its header.
    pub fn open(path: &Path) -> Result<Reader, RecordError> {
        let file = std::fs::File::open(path).map_err(|e| RecordError::io(path, e))?;
        let mut csv = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .from_reader(file);
        let header = csv
            .headers()
            .map_err(|e| RecordError::csv(path, e))?
            .clone();
        if header.is_empty() || (header.len() == 1 && header[0].is_empty()) {
            return Err(RecordError::parse(
                path,
                Some(1),
                "empty file, expected a header",
            ));
        }
        let layout = Layout::from_header(&header, path)?;
        Ok(Reader {
            csv,
            layout,
            path: path.to_path_buf(),
            record: csv::StringRecord::new(),
        })
    }

    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// The next row, `None` at the end of the file.
    pub fn next_row(&mut self) -> Option<Result<RowOwned, RecordError>> {
        match self.csv.read_record(&mut self.record) {
            Ok(false) => None,
            Ok(true) => Some(self.parse()),
            Err(e) => Some(Err(RecordError::csv(&self.path, e))),
        }
    }

    fn parse(&self) -> Result<RowOwned, RecordError> {
        let line = self.record.position().map_or(0, |p| p.line());
        let n = self.layout.states.len();
        let m = self.layout.controllers;
        // Every field but `active` is a float: serde reads the record as a sequence of
        // them; a field that is not a number is named by its column.
        let values: Vec<f64> = self.record.deserialize(None).map_err(|e| {
            let field = match e.kind() {
                csv::ErrorKind::Deserialize { err, .. } => err.field(),
                _ => None,
            }
            .map(|f| f as usize);
            match field {
                Some(f) => RecordError::parse(
                    &self.path,
                    Some(line),
                    format!(
                        "column `{}`: `{}` is not a number",
                        self.layout.column(f),
                        self.record.get(f).unwrap_or("")
                    ),
                ),
                None => RecordError::csv(&self.path, e),
            }
        })?;
        let a = values[1 + n];
        if !(a.fract() == 0.0 && (1.0..=u32::MAX as f64).contains(&a)) {
            return Err(RecordError::parse(
                &self.path,
                Some(line),
                format!(
                    "column `active`: `{}` is not a controller index (1-based)",
                    self.record.get(1 + n).unwrap_or("")
                ),
            ));
        }
        Ok(RowOwned {
            line,
            time_s: values[0],
            x: values[1..1 + n].to_vec(),
            active: a as u32,
            v: values[2 + n..2 + n + m].to_vec(),
            threshold: values[2 + n + m],
            torque: values[3 + n + m],
        })
    }
}

impl Iterator for Reader {
    type Item = Result<RowOwned, RecordError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_row()
    }
}

/// A whole trajectory, column by column (what the figures need).
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    pub layout: Layout,
    /// Sample times [s].
    pub t: Vec<f64>,
    /// The state per sample, in the layout's state order.
    pub x: Vec<Vec<f64>>,
    /// Active controller per sample, 1-based.
    pub active: Vec<u32>,
    /// `V_i` per controller i (outer index: controller, 0-based; inner: sample).
    pub v: Vec<Vec<f64>>,
    /// Detector threshold per sample (inf at detector resets).
    pub threshold: Vec<f64>,
    /// Applied torque per sample.
    pub torque: Vec<f64>,
}

impl Trajectory {
    /// Reads every row of `path`; a file without rows is an error.
    pub fn read(path: &Path) -> Result<Trajectory, RecordError> {
        let mut reader = Reader::open(path)?;
        let layout = reader.layout().clone();
        let mut tr = Trajectory {
            t: Vec::new(),
            x: Vec::new(),
            active: Vec::new(),
            v: vec![Vec::new(); layout.controllers],
            threshold: Vec::new(),
            torque: Vec::new(),
            layout,
        };
        for row in &mut reader {
            let r = row?;
            tr.t.push(r.time_s);
            tr.x.push(r.x);
            tr.active.push(r.active);
            for (col, v) in tr.v.iter_mut().zip(r.v) {
                col.push(v);
            }
            tr.threshold.push(r.threshold);
            tr.torque.push(r.torque);
        }
        if tr.t.is_empty() {
            return Err(RecordError::parse(path, Some(2), "no samples"));
        }
        Ok(tr)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(row: &Row, layout: &Layout) -> String {
        let mut w = Writer::new(Vec::new(), layout.clone(), Path::new("mem")).unwrap();
        w.write(row).unwrap();
        let bytes = w.finish().unwrap();
        let text = String::from_utf8(bytes).unwrap();
        text.lines().nth(1).unwrap().to_string()
    }

    fn float(v: f64) -> String {
        let layout = Layout::new(&["x"], 1);
        let l = line(
            &Row {
                time_s: 0.0,
                x: &[v],
                active: 0,
                v: &[0.0],
                threshold: 0.0,
                torque: 0.0,
            },
            &layout,
        );
        l.split(',').nth(1).unwrap().to_string()
    }

    fn time(t: f64) -> String {
        let layout = Layout::new(&["x"], 1);
        let l = line(
            &Row {
                time_s: t,
                x: &[0.0],
                active: 0,
                v: &[0.0],
                threshold: 0.0,
                torque: 0.0,
            },
            &layout,
        );
        l.split(',').next().unwrap().to_string()
    }

    #[test]
    fn floats_use_exponents_and_round_trip() {
        for (v, want) in [
            (4e-103, "4e-103"),
            (0.5, "0.5"),
            (-3.0, "-3.0"),
            (1e20, "1e20"),
            (0.1 + 0.2, "0.30000000000000004"),
            (f64::INFINITY, "inf"),
            (f64::NAN, "NaN"),
            (-8.271908765400404e-5, "-8.271908765400404e-5"),
        ] {
            let got = float(v);
            assert_eq!(got, want);
            let back = got.parse::<f64>().unwrap();
            assert!(back.to_bits() == v.to_bits() || (v.is_nan() && back.is_nan()));
        }
        for v in [
            f64::MIN_POSITIVE,
            -f64::MAX,
            -2.2250738585072014e-308,
            1.0 / 3.0,
            -1.2345678901234567e-5,
            -8.271908765400404e-5,
        ] {
            let got = float(v);
            assert!(got.len() <= MAX_FIELD, "{v:?}: {got}");
            assert_eq!(got.parse::<f64>().unwrap().to_bits(), v.to_bits());
        }
    }

    #[test]
    fn times_read_as_the_tick_index() {
        let dt = 1.0 / 1000.0;
        assert_eq!(time(59.0 * dt), "0.059");
        assert_eq!(time(0.0), "0");
        assert_eq!(time(-0.0), "0");
        assert_eq!(time(3.0), "3");
        assert_eq!(time(1_799_999.0 / 10_000.0), "179.9999");
        assert_eq!(time(7.0 / 20_000.0), "0.00035");
    }

    #[test]
    fn a_row_is_bounded_whatever_its_values() {
        let layout = Layout::flexible_joint(5);
        let v = [-2.2250738585072014e-308; 5];
        let mut x = [
            4e-103,
            -f64::MAX,
            f64::MIN_POSITIVE,
            -1.2345678901234567e-300,
        ];
        for _ in 0..2 {
            let row = Row {
                time_s: 179.9999,
                x: &x,
                active: 4,
                v: &v,
                threshold: 1.0 / 3.0,
                torque: -1e308,
            };
            let l = line(&row, &layout);
            assert!(
                l.len() <= max_line_len(5),
                "{} > {}",
                l.len(),
                max_line_len(5)
            );
            x = [f64::NAN; 4];
        }
    }

    #[test]
    fn rows_read_back_bit_for_bit_with_the_callers_state_names() {
        let dir = std::env::temp_dir().join(format!("record-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("trajectory.csv");
        let layout = Layout::new(&["twist", "omega_motor", "omega_load"], 2);
        let rows: Vec<([f64; 3], [f64; 2])> = (0..10)
            .map(|k| {
                let e = (-(k as f64)).exp();
                ([e, -e * 1e-9, 0.1 + 0.2], [e * 1e-300, f64::INFINITY])
            })
            .collect();
        write_all(
            &path,
            layout.clone(),
            rows.iter().enumerate().map(|(k, (x, v))| Row {
                time_s: k as f64 * 1e-3,
                x,
                active: k % 2,
                v,
                threshold: f64::NAN,
                torque: -0.0,
            }),
        )
        .unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(
            text.starts_with("time_s,twist,omega_motor,omega_load,active,V1,V2,threshold,torque\n")
        );
        let tr = Trajectory::read(&path).unwrap();
        assert_eq!(tr.layout, layout);
        assert_eq!(tr.t.len(), 10);
        for (k, (x, v)) in rows.iter().enumerate() {
            // Times are written at ns resolution: the tick's k / rate, not k * dt.
            assert_eq!(tr.t[k], k as f64 / 1000.0);
            let bits = |a: &[f64]| a.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&tr.x[k]), bits(x));
            assert_eq!(tr.v[0][k].to_bits(), v[0].to_bits());
            assert_eq!(tr.v[1][k], f64::INFINITY);
            assert_eq!(tr.active[k], (k % 2) as u32 + 1);
            assert!(tr.threshold[k].is_nan());
            assert_eq!(tr.torque[k].to_bits(), (-0.0f64).to_bits());
        }
        let mut r = Reader::open(&path).unwrap();
        assert_eq!(r.next_row().unwrap().unwrap().line, 2);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn malformed_files_name_the_line_and_column() {
        let dir = std::env::temp_dir().join(format!("record-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("trajectory.csv");
        let head = "time_s,a,b,active,V1,threshold,torque\n";
        for (body, want) in [
            (
                "0,1,2,1,3,4,5\n0.001,1,x,1,3,4,5\n",
                "trajectory.csv:3: column `b`: `x`",
            ),
            ("0,1,2,0,3,4,5\n", "trajectory.csv:2: column `active`"),
            (
                "0,1,2,1,3,4\n",
                "trajectory.csv:2: 6 fields, the header has 7",
            ),
            ("", "trajectory.csv:2: no samples"),
        ] {
            std::fs::write(&path, format!("{head}{body}")).unwrap();
            let err = Trajectory::read(&path).unwrap_err().to_string();
            assert!(err.contains(want), "{body:?}: {err}");
        }
        for (header, want) in [
            ("a,time_s,active,V1,threshold,torque\n", "`time_s`"),
            ("time_s,a,V1,threshold,torque\n", "`active`"),
            ("time_s,a,active,threshold,torque\n", "V1..VM"),
            ("time_s,a,active,V1,torque\n", "`threshold`"),
        ] {
            std::fs::write(&path, header).unwrap();
            let err = Reader::open(&path).err().unwrap().to_string();
            assert!(
                err.contains("trajectory.csv:1:") && err.contains(want),
                "{err}"
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
