//! Progress bars on stderr (`indicatif`), for `hil campaign`, the plant process of `hil run`
//! and `bench`. A bar draws only when stderr is a terminal: logs and pipes get no `\r`
//! lines (and callers that want a line per step off a terminal check
//! [`indicatif::ProgressBar::is_hidden`]). The estimate of the time left comes from indicatif's
//! rate estimator, shown only once a step has completed (never `NaN`).
//!
//! Never on the cyclic path: the plant's bar is updated by a thread of its own that reads the
//! loop's tick counter ([`ticks`]).

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A bar of `total` steps counted in `unit` (`runs`, `ticks`, `cells`), hidden off a terminal.
pub fn bar(total: u64, unit: &str) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
    let template =
        format!("  [{{bar:40}}] {{pos}}/{{len}} {unit} ({{percent}} %) {{elapsed}} elapsed{{msg}}");
    bar.set_style(
        ProgressStyle::with_template(&template)
            .expect("a valid template")
            .progress_chars("#> "),
    );
    bar
}

/// Appends the time left to the bar's message once `done` steps are behind it (an estimate
/// from the mean step so far; nothing before the first step, so never `NaN`).
pub fn eta_message(bar: &ProgressBar, done: u64, label: &str) {
    let left = match done {
        0 => String::new(),
        _ => format!(", ~{:.0} s left", bar.eta().as_secs_f64()),
    };
    bar.set_message(format!("{left}  {label}"));
}

/// The plant's progress over `total` ticks, from a thread that only reads `progress` (the
/// loop's published tick count) four times a second; it ends when the count reaches `total`
/// or a stop is requested, leaving the bar with the ticks actually run.
pub fn ticks(total: u64, progress: &'static AtomicU64) -> std::thread::JoinHandle<()> {
    runtime::rt::spawn_other("progress", move || {
        let bar = bar(total, "ticks");
        loop {
            let k = progress.load(Ordering::Relaxed);
            bar.set_position(k);
            if k >= total || runtime::signals::stop_requested() {
                bar.abandon();
                return;
            }
            std::thread::sleep(Duration::from_millis(250));
        }
    })
    .expect("spawn the progress thread")
}
