//! The udp drive link as the scenario configures it: the checks of the `[runtime.drive]`
//! session keys, the key file of a run, the launcher's preflight, and the settings of both
//! ends (`UdpDrive` in the plant process, `DriveServer` in the drive emulator).
//!
//! Key file: `[runtime.drive] key_file` (relative to the scenario file), user-only. Without
//! one, a run whose drive emulator `hil run` spawns gets a fresh key in its run directory
//! (`<run dir>/drive.key`, mode 0600) that both ends read; any other udp run needs a key file
//! or `plaintext = true` (lab only; both ends print a warning at start).

use std::net::UdpSocket;
use std::path::{Path, PathBuf};

use drive::frame::Auth;
use drive::session;
use drive::udp::UdpSettings;
use drive_emulator::server::ServerSettings;
use protocol::timing::Timing;

use crate::runconfig::{Backend, DriveSettings, RawDrive};
use crate::scenario::Scenario;
use plant_emulator::drive::MAX_DRIVE_STATE;
use plant_emulator::PlantFile;

/// The key file of a run without `key_file`.
pub const RUN_KEY: &str = "drive.key";

/// Range checks of the session keys (called by the `[runtime.drive]` resolution).
pub(crate) fn check_drive_keys(raw: &RawDrive) -> Result<(), (&'static str, String)> {
    if let Some(ms) = raw.watchdog_ms {
        if !(ms.is_finite() && (1.0..=10_000.0).contains(&ms)) {
            return Err((
                "runtime.drive.watchdog_ms",
                format!("a time in 1..=10000 ms, got {ms}"),
            ));
        }
    }
    if let Some(p) = raw.watchdog_periods {
        if p > 1_000_000 {
            return Err((
                "runtime.drive.watchdog_periods",
                format!("at most 1000000 periods, got {p}"),
            ));
        }
    }
    if let Some(j) = raw.max_tick_jump {
        if !(1..=10_000_000).contains(&j) {
            return Err((
                "runtime.drive.max_tick_jump",
                format!("within 1..=10000000 ticks (each is integrated when it arrives), got {j}"),
            ));
        }
    }
    if raw.plaintext && raw.key_file.is_some() {
        return Err((
            "runtime.drive.plaintext",
            "plaintext and key_file exclude each other".into(),
        ));
    }
    Ok(())
}

/// After the whole `[runtime.drive]` table resolved: a drive on the wire needs a key.
pub(crate) fn check_key_present(ds: &DriveSettings) -> Result<(), (&'static str, String)> {
    if ds.backend == Backend::Udp && ds.key_file.is_none() && !ds.plaintext && !ds.spawn_emulator {
        return Err((
            "runtime.drive.key_file",
            "a drive on the wire needs a key file shared with the drive (64 hex digits, mode \
             0600; `hil drive-key FILE` makes one), or `plaintext = true` on both sides for a \
             lab link"
                .into(),
        ));
    }
    Ok(())
}

/// The key file the ends of a run read: `key_file`, else `<out>/drive.key`.
pub fn key_path(ds: &DriveSettings, out: &Path) -> PathBuf {
    ds.key_file.clone().unwrap_or_else(|| out.join(RUN_KEY))
}

/// The link's authentication for a process writing into `out`.
pub fn auth(ds: &DriveSettings, out: &Path) -> Result<Auth, String> {
    if ds.plaintext {
        eprintln!("{}", session::PLAINTEXT_WARNING);
        return Ok(Auth::Plaintext);
    }
    session::auth(Some(&key_path(ds, out)), false)
}

/// Before the run directory exists: a drive emulator spawned in this network namespace needs
/// its port free (a busy port fails here, leaving nothing behind).
pub fn preflight<const N: usize, M: PlantFile<N>>(sc: &Scenario<N, M>) -> Result<(), String> {
    let ds = &sc.runtime.drive;
    if ds.backend != Backend::Udp || !ds.spawn_emulator || ds.emulator_netns.is_some() {
        return Ok(());
    }
    if let Some(a) = ds.address {
        UdpSocket::bind(a).map(drop).map_err(|e| {
            format!("the drive emulator cannot listen on {a} (`[runtime.drive] address`): {e}")
        })?;
    }
    Ok(())
}

/// In the new run directory: the run's key file when the launcher spawns the drive emulator
/// and the scenario names none.
pub fn make_run_key<const N: usize, M: PlantFile<N>>(
    sc: &Scenario<N, M>,
    dir: &Path,
) -> Result<(), String> {
    let ds = &sc.runtime.drive;
    if ds.backend != Backend::Udp || !ds.spawn_emulator || ds.plaintext || ds.key_file.is_some() {
        return Ok(());
    }
    let p = dir.join(RUN_KEY);
    if p.exists() {
        // A reused --out: a fresh key for the fresh run.
        std::fs::remove_file(&p).map_err(|e| format!("{}: {e}", p.display()))?;
    }
    session::write_key(&p)
        .map(drop)
        .map_err(|e| format!("{}: cannot create the run's drive key: {e}", p.display()))
}

/// The plant process's end of the link.
pub fn udp_settings<const N: usize, M: PlantFile<N>>(
    sc: &Scenario<N, M>,
    timing: &Timing,
    out: &Path,
) -> Result<UdpSettings, String> {
    let ds = &sc.runtime.drive;
    let address = ds.address.ok_or("[runtime.drive] udp needs an address")?;
    let mut s = UdpSettings::new(address, ds.local, auth(ds, out)?);
    s.handshake_timeout_ns = timing.connect_timeout_ns;
    // Far below the launcher's 5 s grace period.
    s.finish_timeout_ns = 500_000_000;
    s.lost_after_ns = timing.peer_timeout_ns;
    s.max_tick_jump = ds.max_tick_jump(timing);
    s.state_bounds = drive_bounds(&sc.plant.state_limits())?;
    Ok(s)
}

/// The drive emulator's end of the link.
pub fn server_settings<const N: usize, M: PlantFile<N>>(
    sc: &Scenario<N, M>,
    timing: &Timing,
    out: &Path,
) -> Result<ServerSettings, String> {
    let ds = &sc.runtime.drive;
    let watchdog_ns = ds.watchdog_ns(timing);
    Ok(ServerSettings {
        watchdog_ns,
        torque_limit: ds.torque_limit.unwrap_or(sc.plant.torque_limit()),
        faults: ds.faults,
        idle_exit_ns: 30_000_000_000,
        auth: auth(ds, out)?,
        max_tick_jump: ds.max_tick_jump(timing),
        session_idle_ns: (10 * watchdog_ns).max(1_000_000_000),
    })
}

/// The udp link's counters of a finished run, as `hil run` prints them at the end: one line
/// per end (the runtime's, from the plant's report; the drive emulator's, when `hil run`
/// spawned it), every drop reason that counted something named. `runtime` is summary.json's
/// `runtime` section; empty for another backend.
pub fn link_lines(runtime: &serde_json::Value) -> Vec<String> {
    use serde_json::Value;
    if runtime["drive_backend"] != "udp" {
        return Vec::new();
    }
    let n = |v: &Value, k: &str| v[k].as_u64().unwrap_or(0);
    // "dropped 3 (unauthenticated 2, replayed 1)", or "dropped 0".
    let dropped = |v: &Value| {
        let reasons: Vec<(String, u64)> = v
            .as_object()
            .into_iter()
            .flatten()
            .filter_map(|(k, c)| Some((k.replace('_', " "), c.as_u64()?)))
            .collect();
        let total: u64 = reasons.iter().map(|(_, c)| c).sum();
        let named: Vec<String> = reasons
            .iter()
            .filter(|(_, c)| *c > 0)
            .map(|(k, c)| format!("{k} {c}"))
            .collect();
        if named.is_empty() {
            format!("dropped {total}")
        } else {
            format!("dropped {total} ({})", named.join(", "))
        }
    };
    let mut lines = Vec::new();
    let d = &runtime["plant"]["counters"]["drive"];
    if d.is_object() {
        lines.push(format!(
            "udp link, runtime end: frames sent {}, ok {}, lost {}, late {}, reordered {}, duplicated {}, corrupted {}, skipped {}; states missed {}, out of bounds {}; {}",
            n(d, "frames_sent"),
            n(d, "frames_ok"),
            n(d, "frames_lost"),
            n(d, "frames_late"),
            n(d, "frames_reordered"),
            n(d, "frames_duplicated"),
            n(d, "frames_corrupted"),
            n(d, "frames_skipped"),
            n(d, "states_missed"),
            n(d, "states_out_of_bounds"),
            dropped(&d["dropped"]),
        ));
    }
    let e = &runtime["drive_emulator"]["counters"];
    if e.is_object() {
        lines.push(format!(
            "udp link, drive end: setpoints received {}, applied {}, lost {}, stale {}, duplicated {}, corrupted {}; state frames sent {}; watchdog trips {}; {}",
            n(e, "setpoints_received"),
            n(e, "setpoints_applied"),
            n(e, "setpoints_lost"),
            n(e, "setpoints_stale"),
            n(e, "setpoints_duplicated"),
            n(e, "setpoints_corrupted"),
            n(e, "state_frames_sent"),
            n(e, "watchdog_trips"),
            dropped(&e["dropped"]),
        ));
    }
    lines
}

/// The plant's state bounds in the frame's `MAX_DRIVE_STATE` entries: a plant with fewer
/// states pads with 0 (the padding must stay zero: anything else from the peer is refused);
/// a plant with more states does not fit the frame.
pub fn drive_bounds<const N: usize>(bounds: &[f64; N]) -> Result<[f64; MAX_DRIVE_STATE], String> {
    if N > MAX_DRIVE_STATE {
        return Err(format!(
            "a {N}-state plant does not fit the drive frame ({MAX_DRIVE_STATE} states): use `[runtime.drive] backend = \"emulator\"`"
        ));
    }
    let mut out = [0.0; MAX_DRIVE_STATE];
    out[..N].copy_from_slice(bounds);
    Ok(out)
}
