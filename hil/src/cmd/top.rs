//! `hil top RUN_ID`: the live view of a running run in the terminal (ratatui on crossterm).
//! Attaches read-only to the run's status streams (`hil::live`), redraws at the status rate,
//! and exits on `q`, Esc or Ctrl-C, or when the run ends (saying so). `--once` prints one text
//! snapshot instead; without a run id it lists the runs it can see.

use std::io::IsTerminal;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use hil::live::{self, View, Watch};
use hil::runconfig::Role;
use protocol::late::LateKind;
use protocol::status::text_of;
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use ratatui::layout::{Constraint, Layout};
use ratatui::style::{Color, Style, Stylize};
use ratatui::text::Line;
use ratatui::widgets::{Block, Gauge, Paragraph, Row, Sparkline, Table};
use ratatui::{DefaultTerminal, Frame};
use runtime::ports::RunId;

#[derive(clap::Args)]
pub struct Args {
    /// The run to watch (`hil run --run-id`, or the id `hil run` prints); without it, the runs
    /// this user can see are listed.
    pub run_id: Option<String>,
    /// Print one text snapshot and exit (scripts, tests; no terminal needed).
    #[arg(long, visible_alias = "plain")]
    pub once: bool,
}

/// How often the screen is redrawn (the status rate).
const FRAME: Duration = Duration::from_millis(100);

pub fn run(a: Args) -> Result<ExitCode, String> {
    let Some(id) = a.run_id else {
        let runs = live::list();
        if runs.is_empty() {
            return Err("no run is running (start one with `hil run SCENARIO`)".into());
        }
        println!("runs (watch one with `hil top RUN_ID`):");
        for r in runs {
            println!("  {r}");
        }
        return Ok(ExitCode::SUCCESS);
    };
    let run: RunId = id.parse().map_err(|e| format!("RUN_ID: {e}"))?;
    let mut watch = Watch::attach(&run)?;
    let mut view = View::default();
    if a.once {
        // Up to two status periods for every process to be heard from.
        let until = Instant::now() + Duration::from_millis(500);
        loop {
            watch.poll(&mut view);
            if view.last.iter().all(Option::is_some) || Instant::now() >= until {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        print!("{}", view.plain(&run, live::now_ns()));
        watch.detach(view.run_over());
        return Ok(ExitCode::SUCCESS);
    }
    if !std::io::stdout().is_terminal() {
        return Err("hil top needs a terminal; use `hil top RUN_ID --once` for text".into());
    }
    let mut terminal = ratatui::try_init().map_err(|e| format!("terminal: {e}"))?;
    let outcome = ui(&mut terminal, &mut watch, &mut view);
    ratatui::restore();
    let over = outcome.as_ref().is_ok_and(|o| *o == End::RunOver);
    let summary = view.so_far();
    watch.detach(over);
    match outcome.map_err(|e| format!("terminal: {e}"))? {
        End::RunOver => {
            println!(
                "hil top: run {run} ended (verdict so far: {}; the run's own verdict is in its summary.json)",
                summary.verdict
            );
            Ok(ExitCode::SUCCESS)
        }
        End::Quit => Ok(ExitCode::SUCCESS),
    }
}

#[derive(Debug, PartialEq, Eq)]
enum End {
    Quit,
    RunOver,
}

fn ui(terminal: &mut DefaultTerminal, watch: &mut Watch, view: &mut View) -> std::io::Result<End> {
    let mut alive_checked = Instant::now();
    loop {
        watch.poll(view);
        // A process that died without its last status: the run is over once nothing of it
        // is alive (checked once a second: it lists the run's nodes).
        if alive_checked.elapsed() > Duration::from_secs(1) {
            alive_checked = Instant::now();
            view.run_gone = !watch.run_alive();
        }
        let now = live::now_ns();
        terminal.draw(|f| draw(f, watch.run(), view, now))?;
        if view.run_over() {
            // The last frame stays up a moment: the run's end is visible.
            std::thread::sleep(Duration::from_millis(300));
            return Ok(End::RunOver);
        }
        if event::poll(FRAME)? {
            if let Event::Key(k) = event::read()? {
                let ctrl_c =
                    k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL);
                if k.kind == KeyEventKind::Press
                    && (ctrl_c || matches!(k.code, KeyCode::Char('q') | KeyCode::Esc))
                {
                    return Ok(End::Quit);
                }
            }
        }
    }
}

fn draw(f: &mut Frame, run: &RunId, view: &View, now: u64) {
    let [title, sup, gauge, spark, lat, late, verdict, procs, help] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Length(4),
        Constraint::Length(3),
        Constraint::Length(5),
        Constraint::Length(9),
        Constraint::Length(3),
        Constraint::Length(5),
        Constraint::Length(5),
        Constraint::Length(1),
    ])
    .areas(f.area());
    let head = view
        .any()
        .map_or("no status received yet".to_string(), live::header);
    f.render_widget(
        Line::from(format!("hil top: run {run}: {head}")).bold(),
        title,
    );

    let s = view.supervisor();
    let mut lines = Vec::new();
    match s {
        Some(s) => {
            lines.push(Line::from(format!(
                "active controller {}   {}",
                live::controller_name(s),
                live::episode_text(s)
            )));
            lines.push(Line::from(format!(
                "V {}   threshold {}",
                live::num(s.v_active),
                live::num(s.threshold)
            )));
        }
        None => lines.push(Line::from("no supervisor status yet")),
    }
    if view.controllers.len() > 1 {
        lines.push(Line::from(format!(
            "controllers so far: {}",
            view.controllers.join(" -> ")
        )));
    }
    f.render_widget(
        Paragraph::new(lines).block(Block::bordered().title(" supervisor ")),
        sup,
    );

    let ratio = s.map_or(f64::NAN, |s| s.v_active / s.threshold);
    let g = if ratio.is_finite() {
        ratio.clamp(0.0, 1.0)
    } else {
        0.0
    };
    f.render_widget(
        Gauge::default()
            .block(Block::bordered().title(" V against the threshold of law (6) "))
            .gauge_style(Style::new().fg(if g >= 0.9 { Color::Red } else { Color::Green }))
            .ratio(g)
            .label(live::ratio_text(ratio)),
        gauge,
    );
    // V/threshold in percent, newest on the right, as wide as the area.
    let width = spark.width.saturating_sub(2) as usize;
    let data: Vec<u64> = view
        .ratio
        .iter()
        .skip(view.ratio.len().saturating_sub(width))
        .map(|r| {
            if r.is_finite() {
                (r.clamp(0.0, 1.5) * 100.0) as u64
            } else {
                0
            }
        })
        .collect();
    f.render_widget(
        Sparkline::default()
            .block(Block::bordered().title(" V / threshold, last 24 s (100 % = detection) "))
            .max(150)
            .data(&data),
        spark,
    );

    let mut rows = Vec::new();
    for (st, role) in view.rows() {
        for w in st.latency.iter().filter(|w| w.stream[0] != 0) {
            let cells = if w.count == 0 {
                vec!["-".to_string(); 4]
            } else {
                [w.p50_us, w.p99_us, w.p999_us, w.max_us]
                    .map(|x| format!("{x:.1}"))
                    .to_vec()
            };
            let mut r = vec![role.binary().to_string(), text_of(&w.stream)];
            r.extend(cells);
            r.push(w.count.to_string());
            rows.push(Row::new(r));
        }
    }
    f.render_widget(
        Table::new(
            rows,
            [
                Constraint::Length(16),
                Constraint::Length(24),
                Constraint::Length(9),
                Constraint::Length(9),
                Constraint::Length(9),
                Constraint::Length(9),
                Constraint::Length(7),
            ],
        )
        .header(Row::new(["process", "stream", "p50", "p99", "p99.9", "max", "count"]).bold())
        .block(Block::bordered().title(" latency of the last second, us ")),
        lat,
    );

    let kinds: Vec<String> = LateKind::ALL
        .iter()
        .zip(view.late_by_kind())
        .map(|(k, n)| format!("{} {n}", k.as_str()))
        .collect();
    f.render_widget(
        Paragraph::new(kinds.join("   ")).block(Block::bordered().title(" late ticks by kind ")),
        late,
    );

    let so_far = view.so_far();
    let color = match so_far.verdict {
        "FAIL" => Color::Red,
        "AT RISK" => Color::Yellow,
        "PASS so far" => Color::Green,
        _ => Color::Reset,
    };
    let mut vl = vec![Line::from(so_far.verdict).fg(color).bold()];
    vl.extend(so_far.reasons.iter().map(|r| Line::from(format!("- {r}"))));
    f.render_widget(
        Paragraph::new(vl).block(Block::bordered().title(" verdict so far ")),
        verdict,
    );

    let pl: Vec<Line> = Role::ALL
        .iter()
        .enumerate()
        .map(|(i, r)| Line::from(format!("{:<16} {}", r.binary(), view.liveness(i, now))))
        .collect();
    f.render_widget(
        Paragraph::new(pl).block(Block::bordered().title(" processes ")),
        procs,
    );
    f.render_widget(Line::from("q, Esc or Ctrl-C: quit").dim(), help);
}
